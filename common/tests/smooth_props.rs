//! Dubins smoothing of planned paths: the curve starts and ends at the path's ends, passes its
//! waypoints, is never shorter than the polyline, and never touches a no-fly cell.

use std::f64::consts::{FRAC_PI_2, PI, SQRT_2};

use common::borderland::{self, BorderlandWorkspace};
use common::dubins::{DubinsPath, Pose, wrap_pi};
use common::postopt::{LosCost, post_optimize, post_optimize_with_clearance};
use common::repair::{ChangeKind, CurrentPath, RepairOptions, point_at_length, random_change};
use common::rng::SplitMix64;
use common::smooth::{
    FLIGHT_SAMPLE_STEP_M, SmoothError, SmoothOptions, SmoothTuning, SpliceReport, Trajectory,
    flight_clearance_m, smooth_path, smooth_path_with, smooth_spliced,
};
use common::{Budget, Cell, DiffMap, MapDelta, PlanOptions, Point, RiskGrid, VersionedMap, plan};
use proptest::prelude::*;

/// A random risk grid with rectangular no-fly blocks.
fn random_grid(seed: u64, w: u32, h: u32, cs: f64, blocks: u32) -> RiskGrid {
    let mut rng = SplitMix64::new(seed);
    let mut v: Vec<f32> = (0..w * h)
        .map(|_| rng.range_f64(0.05, 0.9) as f32)
        .collect();
    for _ in 0..blocks {
        let bw = 1 + rng.below((w / 4) as u64) as u32;
        let bh = 1 + rng.below((h / 4) as u64) as u32;
        let x0 = rng.below((w - bw) as u64) as u32;
        let y0 = rng.below((h - bh) as u64) as u32;
        for y in y0..y0 + bh {
            for x in x0..x0 + bw {
                v[(y * w + x) as usize] = 1.0;
            }
        }
    }
    RiskGrid::new(w, h, cs, 0.01, v).unwrap()
}

fn random_flyable(grid: &RiskGrid, rng: &mut SplitMix64) -> Option<Cell> {
    for _ in 0..200 {
        let c = Cell::new(
            rng.below(grid.width() as u64) as u32,
            rng.below(grid.height() as u64) as u32,
        );
        if !grid.is_no_fly(c) {
            return Some(c);
        }
    }
    None
}

/// Plans and post-optimizes a random query; `None` when there is no path.
fn planned_polyline(grid: &RiskGrid, rng: &mut SplitMix64) -> Option<Vec<Point>> {
    let s = random_flyable(grid, rng)?;
    let g = random_flyable(grid, rng)?;
    let path = plan(grid, s, g, &PlanOptions::default(), &Budget::unlimited()).ok()?;
    Some(post_optimize(grid, &path.waypoints(grid), LosCost::Exact).points)
}

fn polyline_length(points: &[Point]) -> f64 {
    points.windows(2).map(|w| w[0].dist(w[1])).sum()
}

/// Samples the curve every `step` metres and returns the first sample in a no-fly cell or off
/// the map.
fn sampled_violation(grid: &RiskGrid, t: &Trajectory, step: f64) -> Option<(f64, Point)> {
    let n = (t.length_m / step).ceil() as usize;
    (0..=n).find_map(|i| {
        let s = (i as f64 * step).min(t.length_m);
        let p = t.pose_at(s).point();
        match grid.cell_at(p) {
            Some(c) if !grid.is_no_fly(c) => None,
            _ => Some((s, p)),
        }
    })
}

fn near(a: Point, b: Point, tol: f64) -> bool {
    a.dist(b) <= tol
}

/// Every property of a successful smoothing of `points` on `grid`.
fn check_trajectory(grid: &RiskGrid, points: &[Point], t: &Trajectory) {
    let cs = grid.cell_size_m();
    if let Some((s, p)) = sampled_violation(grid, t, cs / 8.0) {
        panic!("curve enters a no-fly cell at s = {s} m, {p:?}: {t:?}");
    }
    assert!(t.is_clear(grid));
    let first = points[0];
    let last = points[points.len() - 1];
    assert!(near(t.pose_at(0.0).point(), first, 1e-9), "start");
    assert!(near(t.start_pose().point(), first, 1e-9), "start pose");
    assert!(
        near(
            t.pose_at(t.length_m).point(),
            last,
            1e-9 * t.length_m.max(1.0)
        ),
        "end {:?} vs {last:?}",
        t.pose_at(t.length_m)
    );
    assert!(near(t.end_pose().point(), last, 1e-9 * t.length_m.max(1.0)));
    // Through every waypoint, so never shorter than the polyline (a cut corner may be).
    let poly = polyline_length(points);
    assert!(
        t.cut_corners > 0 || t.length_m >= poly - 1e-6,
        "curve {} shorter than polyline {poly}",
        t.length_m
    );
    // Legs join up: each ends where the next starts, with the same heading.
    for w in t.segments.windows(2) {
        let e = w[0].endpoint();
        let s = w[1].start;
        assert!(near(e.point(), s.point(), 1e-9 * t.length_m.max(1.0)));
        assert!(wrap_pi(e.heading_rad - s.heading_rad).abs() < 1e-9);
    }
    // Every input waypoint is on the curve, unless the repair cut its corner.
    for (i, p) in points.iter().enumerate().filter(|_| t.cut_corners == 0) {
        let pr = t.closest(*p, 0.0, f64::INFINITY);
        assert!(
            pr.distance_m < 1e-6,
            "waypoint {i} is {} m off",
            pr.distance_m
        );
    }
    // The reported deviation is what a fine independent sampling finds (within its step).
    if points.len() < 2 {
        assert_eq!(t.length_m, 0.0);
        return;
    }
    let fine = t
        .sample(cs / 32.0)
        .iter()
        .map(|p| {
            points
                .windows(2)
                .map(|w| seg_dist(w[0], w[1], p.point()))
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max);
    assert!(
        (fine - t.max_deviation_m).abs() <= t.deviation_step_m + cs / 32.0 + 1e-9,
        "deviation {} vs fine {fine}",
        t.max_deviation_m
    );
    // The reported risk integral is the one an independent integration finds, within that
    // integration's error bound.
    let (integral, unresolved) = integrate_risk(grid, t);
    assert!(
        (integral - t.cost).abs() <= unresolved + INTEGRAL_ROUNDING * t.cost.max(cs),
        "cost {} vs integrated {integral} (unresolved {unresolved} m)",
        t.cost
    );
}

/// Relative slack of [`integrate_risk`]'s comparison for rounding: both sides sum thousands
/// of terms, and the library's arc cuts come from `acos`/`asin`, whose error grows where an
/// arc is nearly tangent to a cell line.
const INTEGRAL_ROUNDING: f64 = 1e-6;

/// The cell containing `p` (as [`RiskGrid::cell_at`] sees it) and how far `p` is from that
/// cell's edges; the room is zero off the map or on its far edges.
fn cell_and_room(grid: &RiskGrid, p: Point) -> (Option<Cell>, f64) {
    let cs = grid.cell_size_m();
    let (u, v) = (p.x_m / cs, p.y_m / cs);
    let frac = |a: f64| (a - a.floor()).min(a.floor() + 1.0 - a);
    let inside = u < grid.width() as f64 && v < grid.height() as f64;
    let room = if inside {
        frac(u).min(frac(v)) * cs
    } else {
        0.0
    };
    (grid.cell_at(p), room)
}

/// The risk integral along `t`, computed without the library's cell walk, and a bound on its
/// error: `(integral, unresolved_m)`, the exact integral lying within `unresolved_m` (risks
/// are in `[0, 1]`) plus rounding.
///
/// The curve is cut into stretches of at most `cs / 64`. Every point of a stretch `[a, b]` is
/// within arc length, so within distance, `(b - a) / 2` of one of its end points; when both
/// ends lie in the same cell, farther than that from its edges, the whole stretch lies inside
/// that cell and counts exactly. Any other stretch is halved, down to `cs * 2^-30`; those
/// left count at their midpoint's cell and add their length to `unresolved_m` (a few
/// nanometres per cell edge crossed). So do all stretches still unsplit once one of the
/// `cs / 64` stretches has taken `REFINE_BUDGET` evaluations, which only a curve running
/// along a cell line (where the cell it is in is a matter of convention) or grazing one
/// does. A plain midpoint sum gives no such bound: a sample that lands on a cell corner
/// counts a cell the curve only touches there, and a diagonal from one cell centre to another
/// puts samples exactly on corners.
fn integrate_risk(grid: &RiskGrid, t: &Trajectory) -> (f64, f64) {
    const REFINE_BUDGET: usize = 4096;
    let cs = grid.cell_size_m();
    let min_len = cs * (-30f64).exp2();
    let n = (t.length_m / (cs / 64.0)).ceil().max(1.0) as usize;
    let h = t.length_m / n as f64;
    let (mut total, mut unresolved) = (0.0, 0.0);
    let mut stack = Vec::new();
    for i in 0..n {
        let b = if i + 1 == n {
            t.length_m
        } else {
            (i + 1) as f64 * h
        };
        stack.push((i as f64 * h, b));
        let mut evaluations = 0;
        while let Some((a, b)) = stack.pop() {
            let len = b - a;
            evaluations += 1;
            let (ca, ra) = cell_and_room(grid, t.pose_at(a).point());
            let (cb, rb) = cell_and_room(grid, t.pose_at(b).point());
            let reach = 0.5 * len + 1e-9 * cs;
            if let (Some(c), true) = (ca, ca == cb && ra > reach && rb > reach) {
                total += grid.risk(c) * len;
            } else if len <= min_len || evaluations > REFINE_BUDGET {
                // Any risk in [0, 1] keeps the bound; a curve may touch the map's edge, and
                // rounding can put the midpoint just off it.
                let m = grid.cell_at(t.pose_at(0.5 * (a + b)).point());
                total += m.map_or(0.0, |c| grid.risk(c)) * len;
                unresolved += len;
            } else {
                let m = 0.5 * (a + b);
                stack.push((m, b));
                stack.push((a, m));
            }
        }
    }
    (total, unresolved)
}

fn seg_dist(a: Point, b: Point, p: Point) -> f64 {
    let (dx, dy) = (b.x_m - a.x_m, b.y_m - a.y_m);
    let l2 = dx * dx + dy * dy;
    let t = if l2 == 0.0 {
        0.0
    } else {
        (((p.x_m - a.x_m) * dx + (p.y_m - a.y_m) * dy) / l2).clamp(0.0, 1.0)
    };
    a.lerp(b, t).dist(p)
}

/// A random map and query, planned, post-optimized and smoothed without and with corner
/// cutting; every successful curve passes [`check_trajectory`]. Returns the curves.
fn smooth_planned_query(
    seed: u64,
    w: u32,
    h: u32,
    cs: f64,
    blocks: u32,
    radius_cells: f64,
) -> Vec<(RiskGrid, Trajectory)> {
    let grid = random_grid(seed, w, h, cs, blocks);
    let mut rng = SplitMix64::new(seed ^ 0xABCD);
    let Some(points) = planned_polyline(&grid, &mut rng) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    let r = radius_cells * cs;
    let opts = SmoothOptions::new(r, r / 4.0);
    match smooth_path(&grid, &points, &opts) {
        Ok(t) => {
            check_trajectory(&grid, &points, &t);
            assert_eq!(t.cut_corners, 0);
            out.push((grid.clone(), t));
        }
        Err(SmoothError::Unsafe { .. } | SmoothError::DeviationCap { .. }) => {}
        Err(e) => panic!("unexpected error {e}"),
    }
    // The same with corner cutting allowed: still safe, still from end to end.
    let tuning = SmoothTuning {
        cut_corners: true,
        ..SmoothTuning::default()
    };
    match smooth_path_with(&grid, &points, &opts, &tuning) {
        Ok(t) => {
            check_trajectory(&grid, &points, &t);
            out.push((grid, t));
        }
        Err(SmoothError::Unsafe { .. } | SmoothError::DeviationCap { .. }) => {}
        Err(e) => panic!("unexpected error {e}"),
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 96,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn smoothed_plans_stay_out_of_no_fly_cells(
        seed in any::<u64>(),
        w in 16u32..48,
        h in 16u32..48,
        cs in prop::sample::select(vec![1.0, 2.5, 10.0]),
        blocks in 2u32..14,
        radius_cells in 0.3f64..3.0,
    ) {
        smooth_planned_query(seed, w, h, cs, blocks, radius_cells);
    }

    /// What `planner-service plan --post-opt --smooth` returns by default: shortcuts that keep
    /// the flight clearance, and a curve smoothed with it. Neither touches a no-fly cell,
    /// every shortcut keeps the clearance, the cost never rises, the ends stay.
    #[test]
    fn plans_kept_at_the_flight_clearance_stay_out_of_no_fly_cells(
        seed in any::<u64>(),
        w in 16u32..48,
        h in 16u32..48,
        cs in prop::sample::select(vec![1.0, 2.5, 10.0]),
        blocks in 2u32..14,
        radius_cells in 0.3f64..3.0,
    ) {
        let grid = random_grid(seed, w, h, cs, blocks);
        let mut rng = SplitMix64::new(seed ^ 0x5EED);
        let (Some(s), Some(g)) = (random_flyable(&grid, &mut rng), random_flyable(&grid, &mut rng))
        else {
            return Ok(());
        };
        let Ok(path) = plan(&grid, s, g, &PlanOptions::default(), &Budget::unlimited()) else {
            return Ok(());
        };
        let c = flight_clearance_m(&grid);
        let wp = path.waypoints(&grid);
        let po = post_optimize_with_clearance(&grid, &wp, LosCost::Exact, c);
        prop_assert!(po.is_clear(&grid));
        prop_assert!(po
            .points
            .windows(2)
            .all(|l| common::los::segment_keeps_clearance(&grid, l[0], l[1], c)));
        prop_assert!(po.cost <= path.cost + 1e-9 * path.cost.max(1.0));
        prop_assert_eq!(po.points[0], wp[0]);
        prop_assert_eq!(po.points.last(), wp.last());
        let r = radius_cells * cs;
        let opts = SmoothOptions::new(r, r / 4.0);
        let tuning = SmoothTuning {
            clearance_m: c.min(0.5 * opts.min_turn_radius_m),
            ..SmoothTuning::default()
        };
        match smooth_path_with(&grid, &po.points, &opts, &tuning) {
            Ok(t) => check_trajectory(&grid, &po.points, &t),
            Err(SmoothError::Unsafe { .. } | SmoothError::DeviationCap { .. }) => {}
            Err(e) => panic!("unexpected error {e}"),
        }
    }

    /// The exact checker never misses what dense sampling sees, on arbitrary Dubins legs.
    #[test]
    fn exact_check_finds_every_sampled_violation(
        seed in any::<u64>(),
        cs in prop::sample::select(vec![1.0, 3.0]),
        x0 in 0.0f64..1.0, y0 in 0.0f64..1.0, h0 in -PI..PI,
        x1 in 0.0f64..1.0, y1 in 0.0f64..1.0, h1 in -PI..PI,
        rho_cells in 0.2f64..4.0,
    ) {
        let grid = random_grid(seed, 24, 24, cs, 10);
        let side = 24.0 * cs;
        let path = DubinsPath::shortest(
            Pose::new(x0 * side, y0 * side, h0),
            Pose::new(x1 * side, y1 * side, h1),
            rho_cells * cs,
        ).unwrap();
        let t = Trajectory {
            segments: vec![path],
            waypoints: vec![path.start, path.endpoint()],
            length_m: path.length(),
            max_deviation_m: 0.0,
            deviation_step_m: 0.0,
            cost: 0.0,
            inserted_waypoints: 0,
            cut_corners: 0,
            over_cap_legs: 0,
            min_radius_used_m: path.radius_m,
            flight_check: Default::default(),
        };
        if sampled_violation(&grid, &t, cs / 64.0).is_some() {
            prop_assert!(t.first_conflict(&grid).is_some());
        }
        if t.first_conflict(&grid).is_none() {
            let exact = t.risk_integral(&grid).unwrap();
            let n = (t.length_m / (cs / 64.0)).ceil().max(1.0) as usize;
            let h = t.length_m / n as f64;
            let approx: f64 = (0..n)
                .map(|i| grid.risk(grid.cell_at(t.pose_at((i as f64 + 0.5) * h).point()).unwrap()) * h)
                .sum();
            prop_assert!((approx - exact).abs() <= 0.02 * exact.max(cs));
        }
    }
}

/// Queries the property above once failed on, when it compared the cost with a midpoint
/// sum: each curve is one straight diagonal over two cells, from one cell centre to another,
/// so two of the sum's samples lie exactly on cell corners and counted cells the curve only
/// touches there (riskier than the cheap cells the planner chose, by more than the 2 % the
/// sum was allowed). The library's cost was right each time.
#[test]
fn smoothed_diagonals_through_cell_corners_have_their_exact_cost() {
    let cases = [
        (10156062282430528046, 20, 28, 1.0, 9, 1.6320588248541703),
        (13450982682327362243, 23, 18, 2.5, 2, 1.3663571781224153),
        (9430165786199854154, 18, 16, 10.0, 7, 0.7302880630144009),
    ];
    for (seed, w, h, cs, blocks, radius_cells) in cases {
        let curves = smooth_planned_query(seed, w, h, cs, blocks, radius_cells);
        assert_eq!(curves.len(), 2, "seed {seed}");
        for (grid, t) in &curves {
            assert!(
                (t.length_m - 2.0 * SQRT_2 * cs).abs() < 1e-9 * cs,
                "seed {seed}: {t:?}"
            );
            // The check is tight: a cost off by a ten-thousandth of a cell would fail it.
            let (integral, unresolved) = integrate_risk(grid, t);
            assert!(
                unresolved + INTEGRAL_ROUNDING * t.cost.max(cs) < 1e-4 * cs,
                "seed {seed}: unresolved {unresolved}"
            );
            assert!((integral - t.cost).abs() < 1e-4 * cs);
        }
    }
}

/// One re-smoothing after a repair, as the planner does it: a smoothed plan, the UAV some way
/// along its curve, a change ahead of it, and Borderland's repair from the UAV's pose.
struct SpliceCase {
    /// The map after the change.
    grid: RiskGrid,
    old: Trajectory,
    old_points: Vec<Point>,
    s_m: f64,
    pose: Pose,
    /// The repaired polyline, from the pose to the goal.
    points: Vec<Point>,
    opts: SmoothOptions,
    /// The change, from the map `old` was smoothed and checked for flight on to `grid`.
    diff: DiffMap,
}

fn splice_case(seed: u64, radius_cells: f64) -> Option<SpliceCase> {
    let cs = 5.0;
    let grid = random_grid(seed, 44, 32, cs, 5);
    let mut rng = SplitMix64::new(seed ^ 0x5EED);
    let old_points = planned_polyline(&grid, &mut rng)?;
    if old_points.len() < 3 {
        return None;
    }
    let r = radius_cells * cs;
    let opts = SmoothOptions::new(r, r / 4.0);
    let mut old = smooth_path(&grid, &old_points, &opts).ok()?;
    // As the planner does before it publishes a curve.
    old.check_for_flight(&grid, FLIGHT_SAMPLE_STEP_M, None);
    let s_m = old.length_m * rng.range_f64(0.0, 0.5);
    let pose = old.pose_at(s_m);
    // The remaining polyline: the pose, then the vertices after its closest segment.
    let here = pose.point();
    let seg = (0..old_points.len() - 1)
        .min_by(|&a, &b| {
            let d = |i: usize| seg_dist(old_points[i], old_points[i + 1], here);
            d(a).total_cmp(&d(b))
        })
        .unwrap();
    let mut rest = vec![here];
    rest.extend_from_slice(&old_points[seg + 1..]);
    rest.dedup_by(|a, b| a.dist(*b) < 1e-9);
    if rest.len() < 2 {
        return None;
    }
    let pos_cell = grid.cell_at(here)?;
    let goal = grid.cell_at(*old_points.last()?)?;
    let len: f64 = rest.windows(2).map(|w| w[0].dist(w[1])).sum();
    let (_, at) = point_at_length(&rest, len * rng.range_f64(0.25, 0.85));
    let kind = [ChangeKind::NoFlyRect, ChangeKind::RiskBlob][rng.below(2) as usize];
    let patch = random_change(
        &grid,
        grid.cell_at(at)?,
        kind,
        1 + rng.below(4) as u32,
        &mut rng,
        &[pos_cell, goal],
    );
    let mut map = VersionedMap::new(grid, 1, 0);
    let diff: DiffMap = map
        .apply(&MapDelta {
            epoch: 1,
            base_version: 0,
            version: 1,
            patches: vec![patch],
        })
        .ok()?;
    let mut ws = BorderlandWorkspace::new();
    let repaired = borderland::repair(
        &mut ws,
        &map.grid,
        &diff,
        &CurrentPath::new(rest),
        goal,
        &RepairOptions::default(),
        &Budget::unlimited(),
    )
    .ok()?;
    let points = repaired.path?.points;
    Some(SpliceCase {
        grid: map.grid,
        old,
        old_points,
        s_m,
        pose,
        points,
        opts,
        diff,
    })
}

/// Re-smooths a case; checks the curve like any smoothing, and that it starts at the UAV's
/// pose and follows the old curve there when the old legs are kept.
fn check_splice(c: &SpliceCase) -> Option<(Trajectory, Option<SpliceReport>)> {
    let tuning = SmoothTuning {
        start_heading_rad: Some(c.pose.heading_rad),
        ..SmoothTuning::default()
    };
    let (t, report) = match smooth_spliced(
        &c.grid,
        &c.old,
        &c.old_points,
        c.s_m,
        &c.points,
        &c.opts,
        &tuning,
    ) {
        Ok(r) => r,
        Err(SmoothError::Unsafe { .. } | SmoothError::DeviationCap { .. }) => return None,
        Err(e) => panic!("unexpected error {e}"),
    };
    check_trajectory(&c.grid, &c.points, &t);
    let start = t.start_pose();
    assert!(
        near(start.point(), c.pose.point(), 1e-9),
        "{start:?} vs {:?}",
        c.pose
    );
    assert!(wrap_pi(start.heading_rad - c.pose.heading_rad).abs() < 1e-9);
    if let Some(r) = report {
        assert!(
            r.kept_before + r.kept_after >= 1 && r.smoothed_legs >= 1,
            "{r:?}"
        );
        assert_eq!(
            t.segments.len(),
            r.kept_before + r.smoothed_legs + r.kept_after
        );
        // Kept legs are the old curve: from the UAV's pose on, where it flies now; at the end,
        // the old legs themselves.
        if r.kept_before > 0 {
            let first = t.segments[0].length();
            for x in [0.0, 0.5 * first, first] {
                let (a, b) = (t.pose_at(x), c.old.pose_at(c.s_m + x));
                assert!(near(a.point(), b.point(), 1e-6), "{x}: {a:?} vs {b:?}");
            }
        }
        let (new_n, old_n) = (t.segments.len(), c.old.segments.len());
        for k in 0..r.kept_after {
            assert_eq!(t.segments[new_n - 1 - k], c.old.segments[old_n - 1 - k]);
        }
        let cost = t.risk_integral(&c.grid).unwrap();
        assert!(
            (cost - t.cost).abs() <= 1e-9 * cost.max(1.0),
            "{cost} vs {}",
            t.cost
        );
    }
    Some((t, report))
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 128,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    /// Re-smoothing only the repaired stretch never gives a curve through a no-fly cell.
    #[test]
    fn spliced_curves_stay_out_of_no_fly_cells(seed in any::<u64>(), radius_cells in 0.5f64..3.0) {
        if let Some(c) = splice_case(seed, radius_cells) {
            check_splice(&c);
        }
    }
}

/// The last check before a curve flies, passing the legs it keeps from the old curve far from
/// the change on the old curve's own record, answers as the full check: on spliced repairs,
/// and on the old curve itself after the change (where the change often lies under a kept
/// leg, which must be walked again and fail). Both the reuse and the failures happen.
#[test]
fn the_flight_check_reusing_kept_legs_answers_as_the_full_one() {
    let step = FLIGHT_SAMPLE_STEP_M;
    let (mut cases, mut reused, mut refused) = (0, 0, 0);
    for seed in 0..400u64 {
        let Some(c) = splice_case(seed, [0.6, 1.0, 2.0][(seed % 3) as usize]) else {
            continue;
        };
        assert!(c.diff.stamps().is_some());
        let mut curves = vec![c.old.clone()];
        if let Some((t, Some(_))) = check_splice(&c) {
            curves.push(t);
        }
        for mut t in curves {
            // Kept legs, and new ones that came out the same as an old one.
            let old_legs = t
                .segments
                .iter()
                .filter(|l| c.old.segments.contains(l))
                .count();
            let full = t.is_clear_both(&c.grid, step);
            let (got, n) = t.check_for_flight(&c.grid, step, Some((&c.old, &c.diff)));
            assert_eq!(got, full, "seed {seed}: reused {n} legs");
            assert!(
                n <= old_legs,
                "seed {seed}: {n} legs passed on the record, {old_legs} old"
            );
            assert_eq!(got && t.flight_check.is_for(&c.grid), got, "seed {seed}");
            cases += 1;
            reused += n;
            refused += usize::from(!full);
        }
    }
    assert!(cases >= 200, "{cases} cases");
    assert!(reused >= 200, "{reused} legs reused");
    assert!(refused >= 20, "{refused} curves refused");
}

/// A record is used only across the one change it was made before: after a second change the
/// old curve's record is of a grid that is gone, and every leg is walked.
#[test]
fn a_flight_check_record_is_not_used_across_two_changes() {
    let step = FLIGHT_SAMPLE_STEP_M;
    let mut tried = 0;
    for seed in 0..60u64 {
        let Some(c) = splice_case(seed, 1.0) else {
            continue;
        };
        let mut map = VersionedMap::new(c.grid.clone(), 1, 1);
        // A second change, one far corner cell raised a little: it reaches none of the legs
        // of most curves, but the record is of the map before the first change.
        let v = (c.grid.risk(Cell::new(0, 0)) as f32 + 0.01).min(0.99);
        let diff2 = map
            .apply(&MapDelta {
                epoch: 1,
                base_version: 1,
                version: 2,
                patches: vec![common::delta::Patch {
                    x0: 0,
                    y0: 0,
                    width: 1,
                    height: 1,
                    values: vec![v],
                }],
            })
            .unwrap();
        let mut t = c.old.clone();
        let full = t.is_clear_both(&map.grid, step);
        let (got, n) = t.check_for_flight(&map.grid, step, Some((&c.old, &diff2)));
        assert_eq!((got, n), (full, 0), "seed {seed}");
        // With the record made on the map just before the second change, the far change lets
        // the legs pass on it.
        let mut before = c.old.clone();
        if before.check_for_flight(&c.grid, step, None).0 {
            let mut t = c.old.clone();
            let (got, n) = t.check_for_flight(&map.grid, step, Some((&before, &diff2)));
            assert!(got, "seed {seed}");
            assert!(n > 0, "seed {seed}");
            tried += 1;
        }
    }
    assert!(tried >= 10, "{tried}");
}

/// Found by a long run of the property above: Borderland widened two stretches until they
/// touched (one's last point is the next one's first) and replaced both, and rebuilding the
/// path then panicked on the shared point. The repaired path and its spliced curve must come
/// out whole and clear.
#[test]
fn adjacent_repaired_stretches_join_at_their_shared_point() {
    let c = splice_case(5810749590308224592, 0.5).expect("the case repairs");
    check_splice(&c);
}

/// Over many repairs on these small maps more than half the curves keep old legs (a repair
/// that changes all but the ends of a short path keeps none), and they keep about a third of
/// their legs, for about the length a full re-smoothing gives.
#[test]
fn splicing_keeps_old_legs_in_most_repairs() {
    let (mut cases, mut spliced, mut kept, mut legs) = (0, 0, 0, 0);
    let (mut len_spliced, mut len_full) = (0.0, 0.0);
    for seed in 0..400u64 {
        let Some(c) = splice_case(seed, 2.0) else {
            continue;
        };
        let Some((t, report)) = check_splice(&c) else {
            continue;
        };
        cases += 1;
        if let Some(r) = report {
            spliced += 1;
            kept += r.kept_before + r.kept_after;
            legs += r.kept_before + r.smoothed_legs + r.kept_after;
            let tuning = SmoothTuning {
                start_heading_rad: Some(c.pose.heading_rad),
                ..SmoothTuning::default()
            };
            if let Ok(full) = smooth_path_with(&c.grid, &c.points, &c.opts, &tuning) {
                len_spliced += t.length_m;
                len_full += full.length_m;
            }
        }
    }
    eprintln!(
        "splice: {spliced} of {cases} repairs kept old legs, {kept} of {legs} legs kept; \
         spliced curves {:.4} x the length of a full re-smoothing",
        len_spliced / len_full
    );
    assert!(cases >= 100, "{cases}");
    assert!(spliced * 2 >= cases, "{spliced} of {cases}");
    assert!(kept * 4 >= legs, "{kept} of {legs}");
    assert!(
        len_spliced <= 1.02 * len_full,
        "{len_spliced} vs {len_full}"
    );
}

/// Success rate, lengths and deviations over many planned queries, printed for the docs.
#[test]
fn smoothing_statistics_on_planned_paths() {
    let mut ok = 0;
    let mut failed = 0;
    let mut repaired = 0;
    let mut ratio_sum = 0.0;
    let mut max_dev_cells = 0.0_f64;
    let mut tried = 0;
    for seed in 0..200u64 {
        let grid = random_grid(seed, 40, 40, 2.0, 8);
        let mut rng = SplitMix64::new(seed);
        let Some(points) = planned_polyline(&grid, &mut rng) else {
            continue;
        };
        if points.len() < 2 {
            continue;
        }
        tried += 1;
        let opts = SmoothOptions::new(2.0, 0.5);
        match smooth_path(&grid, &points, &opts) {
            Ok(t) => {
                check_trajectory(&grid, &points, &t);
                ok += 1;
                if t.inserted_waypoints > 0 || t.min_radius_used_m < opts.turn_radius_m {
                    repaired += 1;
                }
                ratio_sum += t.length_m / polyline_length(&points);
                max_dev_cells = max_dev_cells.max(t.max_deviation_m / grid.cell_size_m());
            }
            Err(e) => {
                failed += 1;
                assert!(
                    matches!(
                        e,
                        SmoothError::Unsafe { .. } | SmoothError::DeviationCap { .. }
                    ),
                    "{e}"
                );
            }
        }
    }
    println!(
        "{tried} queries: {ok} smoothed ({repaired} repaired), {failed} failed; mean length \
         ratio {:.4}, largest deviation {max_dev_cells:.3} cells",
        ratio_sum / ok.max(1) as f64
    );
    assert!(tried >= 150, "only {tried} plannable queries");
    assert!(ok as f64 >= 0.9 * tried as f64, "{ok} of {tried} smoothed");
}

/// A map from text: `#` no-fly, `.` risk 0.2, `o` risk 0.8 (top line = northern row).
fn map(rows: &[&str], cs: f64) -> RiskGrid {
    let h = rows.len() as u32;
    let w = rows[0].len() as u32;
    let v = rows
        .iter()
        .flat_map(|r| {
            r.chars().map(|c| match c {
                '#' => 1.0,
                'o' => 0.8,
                _ => 0.2,
            })
        })
        .collect();
    RiskGrid::new(w, h, cs, 0.01, v).unwrap()
}

fn centre(grid: &RiskGrid, x: u32, y: u32) -> Point {
    grid.cell_center(Cell::new(x, y))
}

#[test]
fn a_straight_polyline_stays_straight() {
    let grid = RiskGrid::uniform(20, 10, 2.0, 0.3).unwrap();
    let pts = vec![Point::new(3.0, 5.0), Point::new(33.0, 5.0)];
    let t = smooth_path(&grid, &pts, &SmoothOptions::new(4.0, 1.0)).unwrap();
    assert_eq!(t.segments.len(), 1);
    assert!((t.length_m - 30.0).abs() < 1e-12);
    assert!(t.max_deviation_m < 1e-12);
    assert!((t.cost - 0.3 * 30.0).abs() < 1e-6, "cost {}", t.cost);
    check_trajectory(&grid, &pts, &t);
}

#[test]
fn a_right_angle_corner_is_rounded_through_the_vertex() {
    let grid = RiskGrid::uniform(30, 30, 1.0, 0.3).unwrap();
    let pts = vec![
        Point::new(2.0, 5.0),
        Point::new(20.0, 5.0),
        Point::new(20.0, 25.0),
    ];
    let opts = SmoothOptions::new(3.0, 1.0);
    let t = smooth_path(&grid, &pts, &opts).unwrap();
    check_trajectory(&grid, &pts, &t);
    assert_eq!(t.segments.len(), 2);
    assert_eq!(t.inserted_waypoints, 0);
    assert_eq!(t.min_radius_used_m, 3.0);
    // Through the vertex, and longer than the polyline but not by much on open ground.
    assert!(t.closest(pts[1], 0.0, f64::INFINITY).distance_m < 1e-9);
    assert!(
        t.length_m > 38.0 && t.length_m < 38.0 * 1.05,
        "{}",
        t.length_m
    );
    assert!(t.max_deviation_m > 0.01 && t.max_deviation_m <= 1.5 + 1e-9);
    // More heading candidates never make the curve longer (the bisector is among them).
    let naive = smooth_path_with(
        &grid,
        &pts,
        &opts,
        &SmoothTuning {
            heading_candidates: 1,
            ..SmoothTuning::default()
        },
    )
    .unwrap();
    assert!((naive.waypoints[1].heading_rad - FRAC_PI_2 / 2.0).abs() < 1e-12);
    assert!(t.length_m <= naive.length_m + 1e-9);
}

#[test]
fn a_narrow_corridor_forces_a_repair() {
    // An L-shaped corridor three cells wide: a 6 m radius cannot turn in it, 1 m can.
    let rows = [
        "##########",
        "#...######",
        "#...######",
        "#...######",
        "#...######",
        "#.........",
        "#.........",
        "#.........",
        "##########",
    ];
    let grid = map(&rows, 2.0);
    let pts = vec![
        centre(&grid, 2, 1),
        centre(&grid, 2, 6),
        centre(&grid, 9, 6),
    ];
    let opts = SmoothOptions::new(6.0, 1.0);
    let t = smooth_path(&grid, &pts, &opts).unwrap();
    check_trajectory(&grid, &pts, &t);
    assert!(
        t.min_radius_used_m < 6.0 || t.inserted_waypoints > 0,
        "{t:?}"
    );
    // Without the repair the plain Dubins curve would hit the walls.
    let plain = smooth_path_with(
        &grid,
        &pts,
        &SmoothOptions::new(6.0, 6.0),
        &SmoothTuning {
            max_inserted_waypoints: 0,
            ..SmoothTuning::default()
        },
    );
    assert!(
        matches!(plain, Err(SmoothError::Unsafe { leg: 0 | 1, .. })),
        "{plain:?}"
    );
}

#[test]
fn an_impossible_turn_is_an_error_naming_the_leg_and_cell() {
    // A one-cell corridor with a hairpin: no curve of radius >= 3 m fits in 1 m cells.
    let rows = ["#######", "#.....#", "#####.#", "#.....#", "#######"];
    let grid = map(&rows, 1.0);
    let pts = vec![
        centre(&grid, 1, 1),
        centre(&grid, 5, 1),
        centre(&grid, 5, 3),
        centre(&grid, 1, 3),
    ];
    let err = smooth_path(&grid, &pts, &SmoothOptions::new(3.0, 3.0)).unwrap_err();
    match &err {
        SmoothError::Unsafe {
            leg,
            radius_m,
            conflict,
            ..
        } => {
            assert!(*leg <= 2, "{err}");
            assert_eq!(*radius_m, 3.0);
            assert!(conflict.cell.is_none_or(|c| grid.is_no_fly(c)), "{err}");
        }
        other => panic!("expected Unsafe, got {other}"),
    }
    let msg = err.to_string();
    assert!(msg.contains("between waypoints"), "{msg}");
}

#[test]
fn bad_inputs_are_named_errors() {
    let rows = ["....", ".#..", "...."];
    let grid = map(&rows, 1.0);
    let ok = SmoothOptions::new(1.0, 0.5);
    assert_eq!(smooth_path(&grid, &[], &ok), Err(SmoothError::Empty));
    assert!(matches!(
        smooth_path(&grid, &[Point::new(f64::NAN, 1.0)], &ok),
        Err(SmoothError::NonFinite { index: 0, .. })
    ));
    assert!(matches!(
        smooth_path(&grid, &[Point::new(0.5, 0.5), Point::new(9.0, 0.5)], &ok),
        Err(SmoothError::WaypointOutside { index: 1, .. })
    ));
    assert!(matches!(
        smooth_path(&grid, &[Point::new(0.5, 0.5), Point::new(1.5, 1.5)], &ok),
        Err(SmoothError::WaypointNoFly { index: 1, cell, .. }) if cell == Cell::new(1, 1)
    ));
    for (opts, field) in [
        (SmoothOptions::new(0.0, 0.0), "turn_radius_m"),
        (SmoothOptions::new(1.0, f64::NAN), "min_turn_radius_m"),
        (SmoothOptions::new(1.0, 2.0), "min_turn_radius_m"),
    ] {
        match smooth_path(&grid, &[Point::new(0.5, 0.5)], &opts) {
            Err(SmoothError::BadOption { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{opts:?}: {other:?}"),
        }
    }
    let bad_tuning = SmoothTuning {
        heading_candidates: 0,
        ..SmoothTuning::default()
    };
    assert!(matches!(
        smooth_path_with(&grid, &[Point::new(0.5, 0.5)], &ok, &bad_tuning),
        Err(SmoothError::BadOption {
            field: "heading_candidates",
            ..
        })
    ));
}

#[test]
fn a_single_point_is_a_zero_length_trajectory() {
    let grid = RiskGrid::uniform(4, 4, 1.0, 0.5).unwrap();
    let p = Point::new(1.5, 1.5);
    let t = smooth_path(&grid, &[p, p], &SmoothOptions::new(1.0, 1.0)).unwrap();
    assert_eq!(t.length_m, 0.0);
    assert!(t.segments.is_empty());
    assert_eq!(t.pose_at(3.0).point(), p);
    assert_eq!(t.sample(0.1).len(), 1);
    assert_eq!(t.project(Point::new(2.5, 1.5)).0, 0.0);
}

#[test]
fn projection_gives_progress_and_signed_cross_track() {
    let grid = RiskGrid::uniform(40, 40, 1.0, 0.3).unwrap();
    let pts = vec![
        Point::new(2.0, 5.0),
        Point::new(20.0, 5.0),
        Point::new(20.0, 30.0),
        Point::new(35.0, 35.0),
    ];
    let t = smooth_path(&grid, &pts, &SmoothOptions::new(4.0, 1.0)).unwrap();
    let mut rng = SplitMix64::new(3);
    for _ in 0..500 {
        let s = rng.range_f64(0.0, t.length_m);
        let pose = t.pose_at(s);
        // On the curve: projects to itself.
        let (ps, ct) = t.project(pose.point());
        assert!(
            (ps - s).abs() < 1e-6 && ct.abs() < 1e-9,
            "{s} -> {ps}, {ct}"
        );
        // Offset 0.5 m to the left and to the right of the direction of travel.
        let (sn, cs) = pose.heading_rad.sin_cos();
        let left = Point::new(pose.x_m - 0.5 * sn, pose.y_m + 0.5 * cs);
        let right = Point::new(pose.x_m + 0.5 * sn, pose.y_m - 0.5 * cs);
        let (sl, cl) = t.project_near(left, s, 2.0);
        let (sr, cr) = t.project_near(right, s, 2.0);
        assert!(
            (cl - 0.5).abs() < 1e-6,
            "left {cl} at {s} (projected to {sl})"
        );
        assert!(
            (cr + 0.5).abs() < 1e-6,
            "right {cr} at {s} (projected to {sr})"
        );
    }
    // A windowed projection never leaves its window.
    let (s, _) = t.project_near(pts[3], 5.0, 3.0);
    assert!((2.0..=8.0).contains(&s));
    // Sampling is dense and ordered.
    let samples = t.sample(0.25);
    assert!(samples.len() as f64 >= t.length_m / 0.25);
    for w in samples.windows(2) {
        assert!(w[0].point().dist(w[1].point()) <= 0.25 + 1e-9);
    }
    let _ = PI;
}
