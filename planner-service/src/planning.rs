//! The synchronous planning steps behind a plan query and a repair: request checks, riskA*,
//! post-optimization, Dubins smoothing, metrics, the UAV's predicted pose, and whether a held
//! path is touched by `M_diff`. No Zenoh and no clock here: the caller passes the budget and
//! the elapsed times, so everything is unit-testable.

use common::delta::{DiffMap, VersionedMap};
use common::grid::{Cell, Point, RiskGrid};
use common::memo::RepairMemo;
use common::path::{GridPath, Polyline};
use common::postopt::{LosCost, post_optimize_with_clearance};
use common::search::{Budget, PlanError, PlanOptions};
use common::smooth::{
    FLIGHT_SAMPLE_STEP_M, Pose, SmoothError, SmoothOptions, SmoothTuning, Trajectory,
    flight_clearance_m, smooth_path_shared, smooth_spliced_shared,
};
use common::wire::{ErrorCode, ErrorReply, Goal, PathMetrics, PlanRequest, PlannedPath};

/// True when every segment stays on the map and touches no no-fly cell (a single point:
/// its cell is flyable).
pub fn path_is_clear(grid: &RiskGrid, points: &[Point]) -> bool {
    match points {
        [] => false,
        [p] => grid.cell_at(*p).is_some_and(|c| !grid.is_no_fly(c)),
        _ => points
            .windows(2)
            .all(|w| common::los::segment_is_clear(grid, w[0], w[1])),
    }
}

/// Smoothing settings of the service.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmoothSettings {
    /// Radius when the request gives none; 0 = no smoothing.
    pub default_turn_radius_m: f64,
    pub min_turn_radius_m: f64,
}

/// Smallest Dubins turn radius planned, as a fraction of the cell size. The smoother's work
/// grows as the path length over the radius: at 1e-9 m one request held a planning slot for
/// minutes, past any time budget. A radius under 1/20 of a cell changes no cell the curve
/// touches, so nothing is lost by refusing it.
pub const MIN_TURN_RADIUS_CELLS: f64 = 0.05;

/// Checks a turn radius (`what` names the field) against [`MIN_TURN_RADIUS_CELLS`]; 0 means
/// no smoothing and is accepted.
/// A number for a message: as written for everyday magnitudes, in exponent form beyond them
/// (`{}` of 1e307 prints 308 digits).
pub fn fmt_num(x: f64) -> String {
    if x == 0.0 || (1e-4..1e7).contains(&x.abs()) || !x.is_finite() {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

pub fn check_turn_radius(grid: &RiskGrid, what: &str, r: f64) -> Result<(), String> {
    let min = grid.cell_size_m() * MIN_TURN_RADIUS_CELLS;
    if r == 0.0 || r >= min {
        Ok(())
    } else {
        Err(format!(
            "{what} = {} m is below {} m, 1/20 of this map's {} m cells",
            fmt_num(r),
            fmt_num(min),
            fmt_num(grid.cell_size_m())
        ))
    }
}

/// The cell of a world point, or the typed error naming the point and the map's extent.
pub fn endpoint_cell(
    grid: &RiskGrid,
    p: Point,
    what: &str,
    outside: ErrorCode,
    no_fly: ErrorCode,
) -> Result<Cell, ErrorReply> {
    let c = grid.cell_at(p).ok_or_else(|| {
        ErrorReply::new(
            outside,
            format!(
                "{what} ({:.3} m, {:.3} m) is outside the map [0, {:.1}] x [0, {:.1}] m",
                p.x_m,
                p.y_m,
                grid.width_m(),
                grid.height_m()
            ),
        )
    })?;
    if grid.is_no_fly(c) {
        return Err(ErrorReply::new(
            no_fly,
            format!(
                "{what} ({:.3} m, {:.3} m) lies in no-fly cell {c} (risk {:.3})",
                p.x_m,
                p.y_m,
                grid.risk(c)
            ),
        ));
    }
    Ok(c)
}

/// The wire error of a planner failure.
pub fn plan_error_reply(e: &PlanError) -> ErrorReply {
    ErrorReply::new(ErrorCode::from(e), e.to_string())
}

/// The polyline the UAV flies along a grid path: the exact start, the cell centres, the
/// exact goal; post-optimized when asked. Both exact ends lie in their (flyable) end cells,
/// so the glue segments are clear; the result is checked anyway and falls back to the
/// centres.
pub fn grid_path_polyline(
    grid: &RiskGrid,
    start: Point,
    gp: &GridPath,
    goal: Point,
    post_opt: bool,
) -> Polyline {
    let mut pts = Vec::with_capacity(gp.cells.len() + 2);
    pts.push(start);
    pts.extend(gp.cells.iter().map(|&c| grid.cell_center(c)));
    pts.push(goal);
    pts.dedup_by(|a, b| a.dist(*b) < 1e-9);
    let pl = if post_opt {
        Some(post_optimize_with_clearance(
            grid,
            &pts,
            LosCost::Exact,
            flight_clearance_m(grid),
        ))
    } else {
        Polyline::new(grid, pts)
    };
    match pl {
        Some(p) if path_is_clear(grid, &p.points) => p,
        _ => {
            let centres: Vec<Point> = gp.cells.iter().map(|&c| grid.cell_center(c)).collect();
            Polyline::new(grid, centres.clone()).unwrap_or(Polyline {
                points: centres,
                cost: gp.cost,
                length_m: gp.length_m,
            })
        }
    }
}

/// Dubins smoothing from `start_heading`; `None` when the radius is 0 or no safe curve
/// exists (the UAV then flies the polyline, which is clear).
pub fn smooth(
    grid: &RiskGrid,
    points: &[Point],
    turn_radius_m: f64,
    min_turn_radius_m: f64,
    start_heading_rad: f64,
    goal_heading_rad: Option<f64>,
) -> Option<Trajectory> {
    smooth_shared(
        grid,
        points,
        turn_radius_m,
        min_turn_radius_m,
        start_heading_rad,
        goal_heading_rad,
        None,
    )
}

/// [`smooth`] with the Dubins solutions and leg checks of a map change's memo
/// (`common::memo`); the same curve, and the same check before it is published.
pub fn smooth_shared(
    grid: &RiskGrid,
    points: &[Point],
    turn_radius_m: f64,
    min_turn_radius_m: f64,
    start_heading_rad: f64,
    goal_heading_rad: Option<f64>,
    memo: Option<&RepairMemo>,
) -> Option<Trajectory> {
    if turn_radius_m <= 0.0 || points.len() < 2 {
        return None;
    }
    let opts = SmoothOptions {
        turn_radius_m,
        min_turn_radius_m: min_turn_radius_m.min(turn_radius_m),
    };
    let tuning = flight_tuning(grid, &opts, start_heading_rad, goal_heading_rad);
    publishable(
        grid,
        smooth_path_shared(grid, points, &opts, &tuning, memo),
        None,
    )
}

/// The smoother's knobs for a curve a UAV will fly: from its heading, keeping
/// [`flight_clearance_m`] of room from no-fly cells for its tracking error (less when the
/// smallest radius allowed is tighter than that).
fn flight_tuning(
    grid: &RiskGrid,
    opts: &SmoothOptions,
    start_heading_rad: f64,
    goal_heading_rad: Option<f64>,
) -> SmoothTuning {
    SmoothTuning {
        start_heading_rad: Some(start_heading_rad),
        goal_heading_rad,
        clearance_m: flight_clearance_m(grid).min(0.5 * opts.min_turn_radius_m),
        ..SmoothTuning::default()
    }
}

/// The curve to publish from a smoothing result: the smoother promises a clear curve, and a
/// published curve is checked here as well (a UAV flies it and an error in the smoother, or
/// in the memo it may have used, must not reach one), together with the polyline a UAV
/// steers along when it samples the curve. This check never uses a memo.
/// `None`: the UAV flies the polyline.
///
/// `prior`: the curve the UAV flew until a map change, and that change: the legs of it that
/// this curve keeps, far from the change, are known clear from that curve's own check here
/// ([`Trajectory::check_for_flight`], the same answer as walking them again).
fn publishable(
    grid: &RiskGrid,
    r: Result<Trajectory, SmoothError>,
    prior: Option<(&Trajectory, &DiffMap)>,
) -> Option<Trajectory> {
    match r {
        Ok(mut t) => {
            if t.check_for_flight(grid, FLIGHT_SAMPLE_STEP_M, prior).0 {
                return Some(t);
            }
            if t.is_clear(grid) {
                tracing::debug!(
                    "the curve grazes a no-fly cell so closely that its sampled chords touch it; flying the polyline"
                );
            } else {
                tracing::error!(
                    "the smoother returned a curve through a no-fly cell; flying the polyline"
                );
            }
            None
        }
        Err(e) => {
            tracing::debug!("smoothing failed, the polyline is flown instead: {e}");
            None
        }
    }
}

/// Dubins smoothing of a repaired path `points` (from the predicted pose `pred` on `old`, the
/// path held until now): the old curve is kept where the path did not change and re-checked
/// on `grid`; only the changed stretch is smoothed again ([`smooth_spliced`]). Without an old
/// curve this is [`smooth`]. `None` when the radius is 0 or no safe curve exists.
#[allow(clippy::too_many_arguments)]
pub fn resmooth(
    grid: &RiskGrid,
    old: &PlannedPath,
    pred: &Predicted,
    points: &[Point],
    turn_radius_m: f64,
    min_turn_radius_m: f64,
    goal_heading_rad: Option<f64>,
) -> Option<Trajectory> {
    resmooth_shared(
        grid,
        old,
        pred,
        points,
        turn_radius_m,
        min_turn_radius_m,
        goal_heading_rad,
        None,
        None,
    )
}

/// [`resmooth`] with a map change's memo, as [`smooth_shared`], and the change `diff` from
/// the grid the old curve was last checked on, when known: the kept legs that the change
/// cannot reach are not walked again by the last check before publishing (`publishable`).
#[allow(clippy::too_many_arguments)]
pub fn resmooth_shared(
    grid: &RiskGrid,
    old: &PlannedPath,
    pred: &Predicted,
    points: &[Point],
    turn_radius_m: f64,
    min_turn_radius_m: f64,
    goal_heading_rad: Option<f64>,
    memo: Option<&RepairMemo>,
    diff: Option<&DiffMap>,
) -> Option<Trajectory> {
    let start_heading_rad = pred.pose.heading_rad;
    let Some(old_traj) = old.trajectory.as_ref() else {
        return smooth_shared(
            grid,
            points,
            turn_radius_m,
            min_turn_radius_m,
            start_heading_rad,
            goal_heading_rad,
            memo,
        );
    };
    if turn_radius_m <= 0.0 || points.len() < 2 {
        return None;
    }
    let opts = SmoothOptions {
        turn_radius_m,
        min_turn_radius_m: min_turn_radius_m.min(turn_radius_m),
    };
    let tuning = flight_tuning(grid, &opts, start_heading_rad, goal_heading_rad);
    let r = smooth_spliced_shared(
        grid,
        old_traj,
        &old.waypoints,
        pred.traj_s_m,
        points,
        &opts,
        &tuning,
        memo,
    );
    publishable(grid, r.map(|(t, _)| t), diff.map(|d| (old_traj, d)))
}

/// Assembles a [`PlannedPath`] with its metrics.
pub fn planned_path(
    grid: &RiskGrid,
    cells: Vec<Cell>,
    poly: Polyline,
    trajectory: Option<Trajectory>,
    start: Pose,
    expanded: u64,
    plan_time_ms: f64,
) -> PlannedPath {
    let (grid_cost, grid_length_m) = common::path::grid_path_metrics(grid, &cells);
    PlannedPath {
        metrics: PathMetrics {
            grid_cost,
            grid_length_m,
            cost: poly.cost,
            length_m: poly.length_m,
            avg_risk: poly.avg_risk(),
            trajectory_length_m: trajectory.as_ref().map(|t| t.length_m),
            expanded,
            plan_time_ms,
        },
        cells,
        waypoints: poly.points,
        trajectory,
        start,
    }
}

/// Plans a request on `map` (the whole synchronous part of a plan query). `elapsed_ms`
/// reports the wall time for the metrics.
pub fn plan_request(
    map: &VersionedMap,
    req: &PlanRequest,
    smooth_cfg: &SmoothSettings,
    budget: &Budget<'_>,
    elapsed_ms: &dyn Fn() -> f64,
) -> Result<(PlannedPath, Cell), ErrorReply> {
    let grid = &map.grid;
    let with_id = |e: ErrorReply| e.with_request_id(req.request_id);
    req.validate()
        .map_err(|m| with_id(ErrorReply::new(ErrorCode::InvalidRequest, m)))?;
    let start_p = Point::new(req.start.x_m, req.start.y_m);
    let start = endpoint_cell(
        grid,
        start_p,
        "start",
        ErrorCode::StartOutsideMap,
        ErrorCode::StartInNoFly,
    )
    .map_err(with_id)?;
    let goal = endpoint_cell(
        grid,
        req.goal.point(),
        "goal",
        ErrorCode::GoalOutsideMap,
        ErrorCode::GoalInNoFly,
    )
    .map_err(with_id)?;
    let opts = PlanOptions {
        algorithm: req.options.algorithm,
        k: req.options.k,
        ..PlanOptions::default()
    };
    let gp = common::search::plan(grid, start, goal, &opts, budget)
        .map_err(|e| with_id(plan_error_reply(&e)))?;
    let poly = grid_path_polyline(grid, start_p, &gp, req.goal.point(), req.options.post_opt);
    let radius = req
        .options
        .turn_radius_m
        .unwrap_or(smooth_cfg.default_turn_radius_m);
    check_turn_radius(grid, "options.turn_radius_m", radius)
        .map_err(|e| format!("{e} (0 turns smoothing off)"))
        .map_err(|m| with_id(ErrorReply::new(ErrorCode::InvalidRequest, m)))?;
    let traj = smooth(
        grid,
        &poly.points,
        radius,
        smooth_cfg.min_turn_radius_m,
        req.start.heading_rad,
        req.goal.heading_rad,
    );
    let expanded = gp.expanded;
    Ok((
        planned_path(
            grid,
            gp.cells,
            poly,
            traj,
            req.start,
            expanded,
            elapsed_ms(),
        ),
        goal,
    ))
}

/// Where the UAV is on a held path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Predicted {
    pub pose: Pose,
    /// Index of the polyline segment the pose is on (`waypoints[seg] -> waypoints[seg+1]`).
    pub seg: usize,
    /// True when the predicted pose is at (or past) the end of the path.
    pub finished: bool,
    /// Arc length of the pose along the trajectory (0 without one), metres.
    pub traj_s_m: f64,
}

/// Closest point of a polyline to `p`: (segment, point, arc length from the start).
fn project_polyline(points: &[Point], p: Point) -> (usize, Point, f64) {
    let mut best = (0usize, points[0], 0.0f64, f64::INFINITY);
    let mut acc = 0.0;
    for (i, w) in points.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        let (dx, dy) = (b.x_m - a.x_m, b.y_m - a.y_m);
        let l2 = dx * dx + dy * dy;
        let t = if l2 > 0.0 {
            (((p.x_m - a.x_m) * dx + (p.y_m - a.y_m) * dy) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = a.lerp(b, t);
        let d = q.dist(p);
        if d < best.3 {
            best = (i, q, acc + t * l2.sqrt(), d);
        }
        acc += l2.sqrt();
    }
    (best.0, best.1, best.2)
}

/// The point `s` metres along a polyline, with its segment and heading.
fn polyline_at(points: &[Point], s: f64) -> (usize, Point, f64, bool) {
    let mut rest = s.max(0.0);
    for (i, w) in points.windows(2).enumerate() {
        let l = w[0].dist(w[1]);
        if rest <= l && l > 0.0 {
            let h = (w[1].y_m - w[0].y_m).atan2(w[1].x_m - w[0].x_m);
            return (i, w[0].lerp(w[1], rest / l), h, false);
        }
        rest -= l;
    }
    let n = points.len();
    let h = if n >= 2 {
        let (a, b) = (points[n - 2], points[n - 1]);
        (b.y_m - a.y_m).atan2(b.x_m - a.x_m)
    } else {
        0.0
    };
    (n.saturating_sub(2), points[n - 1], h, true)
}

/// The UAV's pose `advance_m` metres further along `path` than `reported` (its last
/// reported pose), on the trajectory when there is one, else on the polyline.
pub fn predict(path: &PlannedPath, reported: Pose, advance_m: f64) -> Predicted {
    let pts = &path.waypoints;
    if pts.len() < 2 {
        return Predicted {
            pose: path.start,
            seg: 0,
            finished: true,
            traj_s_m: 0.0,
        };
    }
    let adv = if advance_m.is_finite() {
        advance_m.max(0.0)
    } else {
        0.0
    };
    let here = Point::new(reported.x_m, reported.y_m);
    if let Some(t) = &path.trajectory
        && t.length_m > 0.0
    {
        let (s, _) = t.project(here);
        let s_pred = s + adv;
        let pose = t.pose_at(s_pred);
        let (seg, _, _) = project_polyline(pts, Point::new(pose.x_m, pose.y_m));
        return Predicted {
            pose,
            seg,
            finished: s_pred >= t.length_m,
            traj_s_m: s_pred.min(t.length_m),
        };
    }
    let (_, _, s) = project_polyline(pts, here);
    let (seg, p, h, finished) = polyline_at(pts, s + adv);
    Predicted {
        pose: Pose {
            x_m: p.x_m,
            y_m: p.y_m,
            heading_rad: h,
        },
        seg,
        finished,
        traj_s_m: 0.0,
    }
}

/// The remaining polyline from a predicted pose: the pose's point, then the waypoints after
/// its segment.
pub fn remaining_points(path: &PlannedPath, pred: &Predicted) -> Vec<Point> {
    let mut pts = vec![Point::new(pred.pose.x_m, pred.pose.y_m)];
    pts.extend_from_slice(&path.waypoints[(pred.seg + 1).min(path.waypoints.len())..]);
    pts.dedup_by(|a, b| a.dist(*b) < 1e-9);
    pts
}

/// Whether a held curve may still be flown from `from_s_m` on: it keeps half the clearance
/// it was published with ([`flight_clearance_m`]) from every no-fly cell of `grid`. A short
/// leg at an end point with less room than twice the clearance is asked for
/// [`common::smooth::end_clearance_m`] of half the clearance: between half and all of what
/// it was published with, all of it (half the end's room) when the end has less room than
/// the clearance. Room for
/// the tracking error, without repairing every curve a change comes near. The one rule for
/// "this held curve needs smoothing again", used by [`touches_diff`] and by the fleet when a
/// repair leaves the polyline as it was.
pub fn held_curve_keeps_room(grid: &RiskGrid, t: &Trajectory, from_s_m: f64) -> bool {
    t.keeps_room_from_where(grid, from_s_m, 0.5 * flight_clearance_m(grid), |_| true)
}

/// True when the remaining path (its polyline and, when present, its Dubins curve sampled at
/// a quarter cell) touches a cell whose risk went up (`M_diff = 1`), or when the curve ahead
/// comes within half the flight clearance of a no-fly cell of `grid` near the raised cells
/// (checked exactly: a curve can clip the corner of a new no-fly cell between two samples).
pub fn touches_diff(
    grid: &RiskGrid,
    diff: &DiffMap,
    remaining: &[Point],
    trajectory: Option<&Trajectory>,
    from_s_m: f64,
) -> bool {
    let Some(bb) = diff.increased_bbox() else {
        return false;
    };
    let in_diff = |c: Cell| diff.contains(c);
    // Only the segments and legs that can reach the box of the change are walked (most of a
    // fleet's paths are far from any one change).
    if let [p] = remaining
        && grid.cell_at(*p).is_some_and(in_diff)
    {
        return true;
    }
    for w in remaining.windows(2) {
        if common::los::may_touch_box(grid, w[0], w[1], bb) {
            let mut hit = false;
            common::los::for_each_touched_cell(grid, w[0], w[1], |c| {
                hit = in_diff(c);
                !hit
            });
            if hit {
                return true;
            }
        }
    }
    if let Some(t) = trajectory {
        let step = grid.cell_size_m() * 0.25;
        // The samples every `step` metres from the start (the end pose last) not yet flown.
        if t.any_sample(
            step,
            |leg| common::smooth::leg_may_reach_box(grid, leg, 0.0, bb),
            |i, pose| {
                (i as f64 + 1.0) * step >= from_s_m
                    && grid.cell_at(pose.point()).is_some_and(in_diff)
            },
        ) {
            return true;
        }
        // The room a held curve keeps, on the legs that can come near a raised cell: the
        // other cells are as they were when the curve was last checked (when it was
        // published, or at an earlier change), and only a raised cell can be a new no-fly
        // cell.
        let room = 0.5 * flight_clearance_m(grid);
        if !t.keeps_room_from_where(grid, from_s_m, room, |leg| {
            common::smooth::leg_may_reach_box(grid, leg, room, bb)
        }) {
            return true;
        }
    }
    false
}

/// True when `new` (a later map) has a higher risk than `old` on some cell the path
/// touches, or is another map altogether (epoch or size).
pub fn risk_increased_along(old: &VersionedMap, new: &VersionedMap, path: &PlannedPath) -> bool {
    let (a, b) = (&old.grid, &new.grid);
    if old.epoch != new.epoch
        || a.width() != b.width()
        || a.height() != b.height()
        || a.cell_size_m() != b.cell_size_m()
    {
        return true;
    }
    let mut cells = common::los::polyline_cells(b, &path.waypoints);
    if let Some(t) = &path.trajectory {
        let step = b.cell_size_m() * 0.25;
        cells.extend(
            t.sample(step)
                .into_iter()
                .filter_map(|p| b.cell_at(Point::new(p.x_m, p.y_m))),
        );
    }
    cells.into_iter().any(|c| b.risk(c) > a.risk(c))
}

/// The goal of a held path as the request gave it.
pub fn goal_point(goal: &Goal) -> Point {
    goal.point()
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::wire::{RequestOptions, UavId};

    fn map() -> VersionedMap {
        // 20 x 20 cells of 10 m, a no-fly wall in column 10 from row 0 to row 14.
        let mut g = RiskGrid::uniform(20, 20, 10.0, 0.2).unwrap();
        for y in 0..15 {
            g.set(Cell::new(10, y), 1.0).unwrap();
        }
        VersionedMap::new(g, 1, 1)
    }

    fn req(sx: f64, sy: f64, gx: f64, gy: f64) -> PlanRequest {
        PlanRequest {
            uav_id: UavId::new("u1").unwrap(),
            request_id: 7,
            start: Pose {
                x_m: sx,
                y_m: sy,
                heading_rad: 0.0,
            },
            goal: Goal {
                x_m: gx,
                y_m: gy,
                heading_rad: None,
            },
            options: RequestOptions {
                turn_radius_m: Some(0.0),
                ..RequestOptions::default()
            },
        }
    }

    const SM: SmoothSettings = SmoothSettings {
        default_turn_radius_m: 0.0,
        min_turn_radius_m: 2.5,
    };

    #[test]
    fn plans_around_the_wall_and_ends_exactly() {
        let m = map();
        let (p, goal) = plan_request(
            &m,
            &req(15.0, 185.0, 185.0, 185.0),
            &SM,
            &Budget::unlimited(),
            &|| 1.0,
        )
        .unwrap();
        assert_eq!(goal, Cell::new(18, 1));
        assert_eq!(p.waypoints.first().unwrap(), &Point::new(15.0, 185.0));
        assert_eq!(p.waypoints.last().unwrap(), &Point::new(185.0, 185.0));
        assert!(path_is_clear(&m.grid, &p.waypoints));
        // it must go below the wall (rows 15+ are y < 50 m)
        assert!(p.waypoints.iter().any(|q| q.y_m < 50.0));
        assert!(p.metrics.cost <= p.metrics.grid_cost + 1e-6);
        assert!(p.trajectory.is_none());
        assert_eq!(p.metrics.plan_time_ms, 1.0);
    }

    #[test]
    fn typed_errors() {
        let m = map();
        let b = Budget::unlimited();
        let code = |r: PlanRequest| plan_request(&m, &r, &SM, &b, &|| 0.0).unwrap_err();
        let e = code(req(105.0, 185.0, 185.0, 185.0));
        assert_eq!((e.code, e.request_id), (ErrorCode::StartInNoFly, 7));
        assert!(e.message.contains("no-fly cell (10, 1)"), "{}", e.message);
        assert_eq!(
            code(req(-1.0, 5.0, 185.0, 185.0)).code,
            ErrorCode::StartOutsideMap
        );
        assert_eq!(
            code(req(5.0, 5.0, 500.0, 5.0)).code,
            ErrorCode::GoalOutsideMap
        );
        assert_eq!(
            code(req(5.0, 5.0, 105.0, 105.0)).code,
            ErrorCode::GoalInNoFly
        );
        assert_eq!(
            code(req(f64::NAN, 5.0, 5.0, 5.0)).code,
            ErrorCode::InvalidRequest
        );
        let stop = || true;
        let e = plan_request(
            &m,
            &req(15.0, 185.0, 185.0, 185.0),
            &SM,
            &Budget::unlimited().with_stop(&stop),
            &|| 0.0,
        );
        // with check_every 4096 a small search may finish first; a 1-expansion cap cannot
        let e2 = plan_request(
            &m,
            &req(15.0, 185.0, 185.0, 185.0),
            &SM,
            &Budget::expansions(1),
            &|| 0.0,
        )
        .unwrap_err();
        assert_eq!(e2.code, ErrorCode::Timeout);
        if let Err(e) = e {
            assert_eq!(e.code, ErrorCode::Cancelled);
        }
    }

    #[test]
    fn a_turn_radius_far_below_a_cell_is_refused() {
        // 10 m cells: the floor is 0.5 m. Before the check, 1e-9 m smoothed for minutes.
        let m = map();
        let with_radius = |r: f64| {
            let mut q = req(15.0, 185.0, 185.0, 185.0);
            q.options.turn_radius_m = Some(r);
            plan_request(&m, &q, &SM, &Budget::unlimited(), &|| 0.0)
        };
        let e = with_radius(1e-9).unwrap_err();
        assert_eq!((e.code, e.request_id), (ErrorCode::InvalidRequest, 7));
        assert_eq!(
            e.message,
            "options.turn_radius_m = 1e-9 m is below 0.5 m, 1/20 of this map's 10 m cells \
             (0 turns smoothing off)"
        );
        assert_eq!(fmt_num(2.5e306), "2.5e306");
        assert_eq!(fmt_num(0.05), "0.05");
        assert_eq!(fmt_num(123456.5), "123456.5");
        assert!(with_radius(0.49).is_err());
        let (p, _) = with_radius(0.5).unwrap();
        assert!(p.trajectory.as_ref().is_some_and(|t| t.is_clear(&m.grid)));
        assert!(with_radius(0.0).unwrap().0.trajectory.is_none());
    }

    #[test]
    fn prediction_walks_the_polyline() {
        let m = map();
        let (p, _) = plan_request(
            &m,
            &req(5.0, 5.0, 95.0, 5.0),
            &SM,
            &Budget::unlimited(),
            &|| 0.0,
        )
        .unwrap();
        // straight line along y = 5 from x = 5 to x = 95
        let pr = predict(
            &p,
            Pose {
                x_m: 20.0,
                y_m: 6.0,
                heading_rad: 0.0,
            },
            30.0,
        );
        assert!(
            (pr.pose.x_m - 50.0).abs() < 1e-9 && (pr.pose.y_m - 5.0).abs() < 1e-9,
            "{pr:?}"
        );
        assert!(pr.pose.heading_rad.abs() < 1e-9);
        assert!(!pr.finished);
        let end = predict(&p, p.start, 1e6);
        assert!(end.finished);
        assert_eq!(
            Point::new(end.pose.x_m, end.pose.y_m),
            Point::new(95.0, 5.0)
        );
        let rest = remaining_points(&p, &pr);
        assert_eq!(rest.first().unwrap(), &Point::new(50.0, 5.0));
        assert_eq!(rest.last().unwrap(), &Point::new(95.0, 5.0));
    }

    #[test]
    fn diff_touch_only_ahead() {
        let m = map();
        let (p, _) = plan_request(
            &m,
            &req(5.0, 5.0, 95.0, 5.0),
            &SM,
            &Budget::unlimited(),
            &|| 0.0,
        )
        .unwrap();
        let mut g2 = m.grid.clone();
        g2.set(Cell::new(2, 19), 0.9).unwrap(); // on the line at x 20..30, y 0..10
        let diff = DiffMap::between(&m.grid, &g2).unwrap();
        let whole: Vec<Point> = p.waypoints.clone();
        assert!(touches_diff(&g2, &diff, &whole, None, 0.0));
        let past = vec![Point::new(50.0, 5.0), Point::new(95.0, 5.0)];
        assert!(!touches_diff(&g2, &diff, &past, None, 0.0));
        let mut g3 = m.grid.clone();
        g3.set(Cell::new(2, 10), 0.9).unwrap(); // far from the line
        let diff3 = DiffMap::between(&m.grid, &g3).unwrap();
        assert!(!touches_diff(&g3, &diff3, &whole, None, 0.0));
    }

    /// A new no-fly cell that the curve clips between two quarter-cell samples, off the
    /// polyline: the exact check must see it.
    /// The test map and a smoothed plan across it, over the end of the wall, at 15 m radius.
    fn curve_over_the_wall() -> (VersionedMap, PlannedPath) {
        let m = map();
        let mut r = req(15.0, 185.0, 185.0, 185.0);
        r.options.turn_radius_m = Some(15.0);
        let (p, _) = plan_request(&m, &r, &SM, &Budget::unlimited(), &|| 0.0).unwrap();
        (m, p)
    }

    /// A new no-fly cell that the held curve does not touch but passes closer than half the
    /// flight clearance needs a repair; one beyond the clearance does not.
    #[test]
    fn diff_touch_keeps_room_for_the_tracking_error() {
        let (m, p) = curve_over_the_wall();
        let t = p.trajectory.as_ref().expect("a smoothed path");
        let c = flight_clearance_m(&m.grid);
        assert!(t.keeps_room(&m.grid, c), "published without its clearance");
        let pts: Vec<Point> = t.sample(0.01).iter().map(|q| q.point()).collect();
        let cs = m.grid.cell_size_m();
        let dist = |cell: Cell| {
            pts.iter()
                .map(|&q| m.grid.dist_to_cell(cell, q))
                .fold(f64::INFINITY, f64::min)
        };
        let cells: Vec<(Cell, f64)> = (0..m.grid.width())
            .flat_map(|x| (0..m.grid.height()).map(move |y| Cell::new(x, y)))
            .filter(|&cell| !m.grid.is_no_fly(cell))
            .map(|cell| (cell, dist(cell)))
            .collect();
        let touches = |cell: Cell| {
            let mut g2 = m.grid.clone();
            g2.set(cell, 1.0).unwrap();
            let diff = DiffMap::between(&m.grid, &g2).unwrap();
            touches_diff(&g2, &diff, &p.waypoints, Some(t), 0.0)
        };
        // The curve keeps `c` from existing no-fly cells, so any cell this close is new.
        let near = cells
            .iter()
            .filter(|(_, d)| *d > 0.05 && *d < 0.5 * c - 0.05);
        let far = cells.iter().filter(|(_, d)| *d > c + 0.05 && *d < 0.5 * cs);
        let (mut n_near, mut n_far) = (0, 0);
        for &(cell, d) in near {
            assert!(touches(cell), "{cell:?} at {d:.3} m left alone");
            n_near += 1;
        }
        for &(cell, d) in far {
            let on_line = common::los::polyline_cells(&m.grid, &p.waypoints).contains(&cell);
            if !on_line {
                assert!(!touches(cell), "{cell:?} at {d:.3} m repaired");
                n_far += 1;
            }
        }
        assert!(
            n_near > 0 && n_far > 0,
            "{n_near} near, {n_far} far cells: no case"
        );
    }

    /// The touch test as first written: every cell of the polyline and every quarter-cell
    /// sample of the curve, with no box prefilter.
    fn touches_diff_walking_everything(
        grid: &RiskGrid,
        diff: &DiffMap,
        remaining: &[Point],
        trajectory: Option<&Trajectory>,
        from_s_m: f64,
    ) -> bool {
        if diff.is_empty() {
            return false;
        }
        if common::los::polyline_cells(grid, remaining)
            .into_iter()
            .any(|c| diff.contains(c))
        {
            return true;
        }
        if let Some(t) = trajectory {
            let step = grid.cell_size_m() * 0.25;
            for (i, pose) in t.sample(step).into_iter().enumerate() {
                if (i as f64 + 1.0) * step < from_s_m {
                    continue;
                }
                if grid.cell_at(pose.point()).is_some_and(|c| diff.contains(c)) {
                    return true;
                }
            }
            if diff.increased_count() > 0 && !held_curve_keeps_room(grid, t, from_s_m) {
                return true;
            }
        }
        false
    }

    /// Random raised rectangles, near the path, on it and far from it, and random flown
    /// distances: the touch test with its box prefilters answers as walking everything.
    #[test]
    fn the_touch_test_with_box_prefilters_answers_as_walking_everything() {
        let (m, p) = curve_over_the_wall();
        let t = p.trajectory.as_ref().expect("a smoothed path");
        let mut rng = common::rng::SplitMix64::new(19);
        let (mut yes, mut no) = (0, 0);
        for round in 0..400 {
            let mut g2 = m.grid.clone();
            let (w, h) = (1 + rng.below(4) as u32, 1 + rng.below(4) as u32);
            let (x0, y0) = (
                rng.below(20 - w as u64) as u32,
                rng.below(20 - h as u64) as u32,
            );
            let v = if round % 2 == 0 { 1.0 } else { 0.9 };
            for y in y0..y0 + h {
                for x in x0..x0 + w {
                    if !m.grid.is_no_fly(Cell::new(x, y)) {
                        g2.set(Cell::new(x, y), v).unwrap();
                    }
                }
            }
            let diff = DiffMap::between(&m.grid, &g2).unwrap();
            let from = rng.range_f64(0.0, t.length_m);
            let k = rng.below(p.waypoints.len() as u64) as usize;
            let rest = &p.waypoints[k..];
            for (pts, traj) in [(rest, Some(t)), (rest, None), (&p.waypoints[..], Some(t))] {
                let want = touches_diff_walking_everything(&g2, &diff, pts, traj, from);
                assert_eq!(
                    touches_diff(&g2, &diff, pts, traj, from),
                    want,
                    "rect ({x0}, {y0}) {w} x {h}, from {from}"
                );
                if want {
                    yes += 1;
                } else {
                    no += 1;
                }
            }
        }
        assert!(yes > 200 && no > 200, "{yes} touched, {no} not");
        // Cells that only the curve's samples reach (not the polyline), raised below no-fly
        // so that only the samples can see them.
        let line = common::los::polyline_cells(&m.grid, &p.waypoints);
        let mut only_curve: Vec<Cell> = t
            .sample(m.grid.cell_size_m() * 0.25)
            .iter()
            .filter_map(|q| m.grid.cell_at(q.point()))
            .filter(|c| !line.contains(c))
            .collect();
        only_curve.dedup();
        assert!(only_curve.len() >= 3, "{only_curve:?}");
        for c in only_curve {
            let mut g2 = m.grid.clone();
            g2.set(c, 0.9).unwrap();
            let diff = DiffMap::between(&m.grid, &g2).unwrap();
            assert!(touches_diff_walking_everything(
                &g2,
                &diff,
                &p.waypoints,
                Some(t),
                0.0
            ));
            assert!(
                touches_diff(&g2, &diff, &p.waypoints, Some(t), 0.0),
                "{c:?}"
            );
        }
    }

    /// A curve that already passed too close to a no-fly cell (published so, or from an
    /// older map) is not touched by a change far from it: only raised cells can be new
    /// no-fly cells, and they are far. The test that walked the whole curve said "touched"
    /// at every change anywhere.
    #[test]
    fn a_change_far_from_the_curve_does_not_touch_it() {
        let (m, p) = curve_over_the_wall();
        let t = p.trajectory.as_ref().expect("a smoothed path");
        let c = flight_clearance_m(&m.grid);
        let pts: Vec<Point> = t.sample(0.01).iter().map(|q| q.point()).collect();
        let line = common::los::polyline_cells(&m.grid, &p.waypoints);
        let close = (0..m.grid.width())
            .flat_map(|x| (0..m.grid.height()).map(move |y| Cell::new(x, y)))
            .filter(|&cell| !m.grid.is_no_fly(cell) && !line.contains(&cell))
            .find(|&cell| {
                let d = pts
                    .iter()
                    .map(|&q| m.grid.dist_to_cell(cell, q))
                    .fold(f64::INFINITY, f64::min);
                d > 0.05 && d < 0.5 * c - 0.05
            })
            .expect("a cell within half the clearance of the curve");
        let mut before = m.grid.clone();
        before.set(close, 1.0).unwrap();
        let mut after = before.clone();
        // The south-west corner cell, far from the path along the north edge.
        let far = Cell::new(0, 19);
        after.set(far, 0.9).unwrap();
        let diff = DiffMap::between(&before, &after).unwrap();
        assert!(touches_diff_walking_everything(
            &after,
            &diff,
            &p.waypoints,
            Some(t),
            0.0
        ));
        assert!(!touches_diff(&after, &diff, &p.waypoints, Some(t), 0.0));
        // Raised next to the curve instead, it touches.
        let mut near = before.clone();
        near.set(close, 0.5).unwrap();
        let mut near2 = near.clone();
        near2.set(close, 1.0).unwrap();
        let diff = DiffMap::between(&near, &near2).unwrap();
        assert!(touches_diff(&near2, &diff, &p.waypoints, Some(t), 0.0));
    }

    #[test]
    fn diff_touch_sees_a_curve_clipping_a_new_no_fly_cell() {
        let (m, p) = curve_over_the_wall();
        let t = p.trajectory.as_ref().expect("a smoothed path");
        let cells = |step: f64| -> std::collections::BTreeSet<(u32, u32)> {
            t.sample(step)
                .iter()
                .filter_map(|q| m.grid.cell_at(Point::new(q.x_m, q.y_m)))
                .map(|c| (c.x, c.y))
                .collect()
        };
        let sampled = cells(m.grid.cell_size_m() * 0.25);
        let on_line: std::collections::BTreeSet<(u32, u32)> =
            common::los::polyline_cells(&m.grid, &p.waypoints)
                .into_iter()
                .map(|c| (c.x, c.y))
                .collect();
        let clipped = cells(0.005)
            .into_iter()
            .find(|c| !sampled.contains(c) && !on_line.contains(c))
            .expect("the curve clips some cell between samples");
        let mut g2 = m.grid.clone();
        g2.set(Cell::new(clipped.0, clipped.1), 1.0).unwrap();
        let diff = DiffMap::between(&m.grid, &g2).unwrap();
        assert!(touches_diff(&g2, &diff, &p.waypoints, Some(t), 0.0));
    }
}
