//! The memo of a map change (`common::memo`) changes no answer: Borderland repairs and Dubins
//! smoothing (whole paths and spliced stretches) of many UAVs that share a street give, with
//! one memo shared between two workspaces, exactly what each gives alone; and the memo was
//! really used (its hit counts are checked), so the comparison is not empty.

use std::sync::Arc;

use common::borderland::{self, BorderlandWorkspace};
use common::memo::{MemoStats, RepairMemo};
use common::postopt::{LosCost, post_optimize};
use common::repair::{Branch, CurrentPath, RepairOptions, RepairReport, point_at_length};
use common::rng::SplitMix64;
use common::smooth::{
    SmoothOptions, SmoothTuning, smooth_path_shared, smooth_path_with, smooth_spliced,
    smooth_spliced_shared,
};
use common::{Budget, Cell, MapDelta, Patch, PlanOptions, RiskGrid, VersionedMap, plan};

/// 60 x 30 cells of 5 m: random risk, scattered no-fly cells, and a low-risk street along
/// rows 13-16 that the UAVs' paths funnel into.
fn street_grid(rng: &mut SplitMix64) -> RiskGrid {
    let (w, h) = (60u32, 30u32);
    let mut v = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for _ in 0..w {
            v.push(if (13..=16).contains(&y) {
                rng.range_f64(0.02, 0.05) as f32
            } else if rng.next_f64() < 0.03 {
                1.0
            } else {
                rng.range_f64(0.1, 0.6) as f32
            });
        }
    }
    RiskGrid::new(w, h, 5.0, 0.01, v).unwrap()
}

fn flyable_in(rng: &mut SplitMix64, g: &RiskGrid, x: (u32, u32), y: (u32, u32)) -> Cell {
    loop {
        let c = Cell::new(
            x.0 + rng.below((x.1 - x.0) as u64) as u32,
            y.0 + rng.below((y.1 - y.0) as u64) as u32,
        );
        if !g.is_no_fly(c) {
            return c;
        }
    }
}

/// A block across the street: no-fly or (one time in three) a higher risk.
fn street_block(rng: &mut SplitMix64, m: &VersionedMap) -> MapDelta {
    let x0 = 26 + rng.below(6) as u32;
    let (w, h) = (2 + rng.below(3) as u32, 8 + rng.below(5) as u32);
    let y0 = 15 - h / 2;
    let value = if rng.below(3) == 0 { 0.9 } else { 1.0 };
    MapDelta {
        epoch: 1,
        base_version: m.version,
        version: m.version + 1,
        patches: vec![Patch {
            x0,
            y0,
            width: w,
            height: h,
            values: vec![value; (w * h) as usize],
        }],
    }
}

/// The report without the fields that say how the answer was obtained (memo hits, and the
/// border-land rings a shared search did not need to build).
fn answer_of(r: &RepairReport) -> RepairReport {
    RepairReport {
        shared: 0,
        cells_visited: 0,
        ..r.clone()
    }
}

fn add(total: &mut MemoStats, s: MemoStats) {
    total.search_hits += s.search_hits;
    total.search_runs += s.search_runs;
    total.piece_hits += s.piece_hits;
    total.piece_runs += s.piece_runs;
    total.dubins_hits += s.dubins_hits;
    total.dubins_runs += s.dubins_runs;
    total.leg_hits += s.leg_hits;
    total.leg_runs += s.leg_runs;
    total.deviation_hits += s.deviation_hits;
    total.deviation_runs += s.deviation_runs;
}

#[test]
fn shared_repairs_and_smoothing_equal_those_done_alone() {
    let mut total = MemoStats::default();
    let (mut repairs, mut curves, mut spliced) = (0, 0, 0);
    for seed in 0..24u64 {
        let mut rng = SplitMix64::new(seed);
        let g0 = street_grid(&mut rng);
        // UAVs from the west end to the east end: their paths share the street.
        let mut paths = Vec::new();
        for _ in 0..10 {
            let s = flyable_in(&mut rng, &g0, (0, 8), (8, 22));
            let t = flyable_in(&mut rng, &g0, (52, 60), (8, 22));
            let Ok(gp) = plan(&g0, s, t, &PlanOptions::default(), &Budget::unlimited()) else {
                continue;
            };
            let pts = post_optimize(&g0, &gp.waypoints(&g0), LosCost::Exact).points;
            paths.push((pts, t));
        }
        let mut map = VersionedMap::new(g0.clone(), 1, 0);
        let diff = map.apply(&street_block(&mut rng, &map)).unwrap();
        let g1 = &map.grid;
        let mut opts = RepairOptions {
            clearance_m: if seed % 2 == 0 { 0.0 } else { 1.0 },
            ..RepairOptions::default()
        };
        // The paper's Borderland alone every third map: its border-land searches decide.
        opts.borderland.refine = seed % 3 != 0;
        let sopts = SmoothOptions {
            turn_radius_m: 10.0,
            min_turn_radius_m: 2.5,
        };
        let tuning = SmoothTuning {
            clearance_m: 1.0,
            ..SmoothTuning::default()
        };
        let memo = Arc::new(RepairMemo::new(g1));
        // Two workspaces take turns with the memo, as two repair threads would.
        let mut shared_ws = [BorderlandWorkspace::new(), BorderlandWorkspace::new()];
        for ws in &mut shared_ws {
            ws.share(Some(memo.clone()));
        }
        for (i, (pts, goal)) in paths.iter().enumerate() {
            // The UAV some way along its path.
            let len: f64 = pts.windows(2).map(|w| w[0].dist(w[1])).sum();
            let (seg, pos) = point_at_length(pts, len * rng.range_f64(0.0, 0.2));
            let path = CurrentPath::new(pts.clone()).from_position(seg, pos);
            let repair_in = |ws: &mut BorderlandWorkspace| {
                borderland::repair(ws, g1, &diff, &path, *goal, &opts, &Budget::unlimited())
                    .unwrap()
            };
            let alone = repair_in(&mut BorderlandWorkspace::new());
            let with = repair_in(&mut shared_ws[i % 2]);
            assert_eq!(alone.path, with.path, "seed {seed}, UAV {i}");
            assert_eq!(
                answer_of(&alone.report),
                answer_of(&with.report),
                "seed {seed}, UAV {i}"
            );
            repairs += 1;
            let Some(new) = alone.path else { continue };
            // The repaired path smoothed whole, with and without the memo.
            let a = smooth_path_with(g1, &new.points, &sopts, &tuning);
            let b = smooth_path_shared(g1, &new.points, &sopts, &tuning, Some(&memo));
            assert_eq!(a, b, "seed {seed}, UAV {i}: smoothing");
            curves += a.is_ok() as usize;
            // Spliced into the curve of the old path, smoothed on the old map.
            let Ok(old) = smooth_path_with(&g0, &path.points, &sopts, &tuning) else {
                continue;
            };
            let a = smooth_spliced(g1, &old, &path.points, 0.0, &new.points, &sopts, &tuning);
            let b = smooth_spliced_shared(
                g1,
                &old,
                &path.points,
                0.0,
                &new.points,
                &sopts,
                &tuning,
                Some(&memo),
            );
            assert_eq!(a, b, "seed {seed}, UAV {i}: splice");
            spliced += matches!(a, Ok((_, Some(_)))) as usize;
        }
        add(&mut total, memo.stats());
    }
    assert!(
        repairs > 150 && curves > 100 && spliced > 50,
        "{repairs} repairs, {curves} curves, {spliced} splices"
    );
    // Sharing happened at every level the memo covers.
    assert!(total.search_hits > 100, "{total:?}");
    assert!(total.piece_hits > 10, "{total:?}");
    assert!(total.dubins_hits > 1000, "{total:?}");
    assert!(total.leg_hits > 100, "{total:?}");
    assert!(total.deviation_hits > 100, "{total:?}");
}

#[test]
fn a_memo_kept_across_a_change_is_not_used() {
    let mut rng = SplitMix64::new(7);
    let g0 = street_grid(&mut rng);
    let s = flyable_in(&mut rng, &g0, (0, 8), (8, 22));
    let t = flyable_in(&mut rng, &g0, (52, 60), (8, 22));
    let gp = plan(&g0, s, t, &PlanOptions::default(), &Budget::unlimited()).unwrap();
    let pts = post_optimize(&g0, &gp.waypoints(&g0), LosCost::Exact).points;
    let mut map = VersionedMap::new(g0, 1, 0);
    // A memo made before the change, kept (wrongly) after it: the change wrote the grid in
    // place, and the memo must not answer for its new contents.
    let memo = Arc::new(RepairMemo::new(&map.grid));
    let before = map.grid.clone();
    let diff = map.apply(&street_block(&mut rng, &map)).unwrap();
    assert!(memo.is_for(&before) && !memo.is_for(&map.grid));
    // Fill it on the old contents, so that a wrong use would find answers.
    let mut ws = BorderlandWorkspace::new();
    ws.share(Some(memo.clone()));
    for _ in 0..2 {
        borderland::repair(
            &mut ws,
            &before,
            &diff,
            &CurrentPath::new(pts.clone()),
            t,
            &RepairOptions::default(),
            &Budget::unlimited(),
        )
        .unwrap();
    }
    let filled = memo.stats();
    assert!(filled.search_hits > 0, "{filled:?}");
    let mut ws = BorderlandWorkspace::new();
    ws.share(Some(memo.clone()));
    let path = CurrentPath::new(pts);
    let opts = RepairOptions::default();
    let with = borderland::repair(
        &mut ws,
        &map.grid,
        &diff,
        &path,
        t,
        &opts,
        &Budget::unlimited(),
    )
    .unwrap();
    let alone = borderland::repair(
        &mut BorderlandWorkspace::new(),
        &map.grid,
        &diff,
        &path,
        t,
        &opts,
        &Budget::unlimited(),
    )
    .unwrap();
    assert_eq!(with, alone);
    assert_eq!(with.report.shared, 0);
    assert_eq!(memo.stats(), filled, "the memo was used on other contents");
    let sopts = SmoothOptions {
        turn_radius_m: 10.0,
        min_turn_radius_m: 2.5,
    };
    let pts = &alone.path.unwrap().points;
    let tuning = SmoothTuning::default();
    assert_eq!(
        smooth_path_shared(&map.grid, pts, &sopts, &tuning, Some(&memo)),
        smooth_path_with(&map.grid, pts, &sopts, &tuning)
    );
    assert_eq!(memo.stats(), filled, "the memo was used on other contents");
}

/// Two UAVs whose stretches start and end in the same cells round the same area, but whose
/// old stretches run through other cells, ask different questions: the paper's border land
/// holds the old stretch's cells, and each gets the answer it would get alone.
#[test]
fn stretches_with_the_same_ends_through_other_cells_get_their_own_answers() {
    let g0 = RiskGrid::uniform(40, 24, 5.0, 0.1).unwrap();
    let mut map = VersionedMap::new(g0, 1, 0);
    let delta = MapDelta {
        epoch: 1,
        base_version: 0,
        version: 1,
        patches: vec![Patch {
            x0: 19,
            y0: 10,
            width: 2,
            height: 4,
            values: vec![0.9; 8],
        }],
    };
    let diff = map.apply(&delta).unwrap();
    let g = &map.grid;
    let c = |x: u32, y: u32| g.cell_center(Cell::new(x, y));
    let goal = Cell::new(25, 12);
    // The same ends, (14, 12) and (25, 12), close enough to the area that each stretch is
    // the whole path; one straight, one zigzag through other cells.
    let straight = CurrentPath::new(vec![c(14, 12), c(25, 12)]);
    let zigzag = CurrentPath::new(vec![c(14, 12), c(16, 9), c(19, 11), c(22, 9), c(25, 12)]);
    let mut opts = RepairOptions::default();
    opts.borderland.refine = false;
    let memo = Arc::new(RepairMemo::new(g));
    let mut ws = BorderlandWorkspace::new();
    ws.share(Some(memo.clone()));
    let mut answers = Vec::new();
    for path in [&straight, &zigzag, &straight] {
        let with =
            borderland::repair(&mut ws, g, &diff, path, goal, &opts, &Budget::unlimited()).unwrap();
        let alone = borderland::repair(
            &mut BorderlandWorkspace::new(),
            g,
            &diff,
            path,
            goal,
            &opts,
            &Budget::unlimited(),
        )
        .unwrap();
        assert_eq!(with.path, alone.path);
        assert_eq!(answer_of(&with.report), answer_of(&alone.report));
        let st = &alone.report.stretches;
        assert_eq!(st.len(), 1);
        assert!(
            st[0].first_segment == 0 && st[0].branch == Branch::Circumnavigate,
            "{st:?}"
        );
        answers.push(alone.path.unwrap().points);
    }
    // The two questions had different answers, and the straight one was asked twice.
    assert_ne!(answers[0], answers[1]);
    assert!(memo.stats().search_hits >= 1, "{:?}", memo.stats());
}

/// A repair that ran out of expansions stores nothing that a later repair with a larger
/// budget could take for an answer, and a stored answer is not given to a repair whose
/// budget would not have covered it.
#[test]
fn budgets_are_respected_by_shared_answers() {
    let mut rng = SplitMix64::new(5);
    let g0 = street_grid(&mut rng);
    let s = flyable_in(&mut rng, &g0, (0, 8), (8, 22));
    let t = flyable_in(&mut rng, &g0, (52, 60), (8, 22));
    let gp = plan(&g0, s, t, &PlanOptions::default(), &Budget::unlimited()).unwrap();
    let path = CurrentPath::new(post_optimize(&g0, &gp.waypoints(&g0), LosCost::Exact).points);
    let mut map = VersionedMap::new(g0, 1, 0);
    let diff = map.apply(&street_block(&mut rng, &map)).unwrap();
    let g = &map.grid;
    let opts = RepairOptions::default();
    let alone = |budget: &Budget| {
        borderland::repair(
            &mut BorderlandWorkspace::new(),
            g,
            &diff,
            &path,
            t,
            &opts,
            budget,
        )
    };
    let full = alone(&Budget::unlimited()).unwrap();
    assert!(full.report.expanded > 4, "{:?}", full.report);
    let tight = Budget::expansions(full.report.expanded / 2);
    let memo = Arc::new(RepairMemo::new(g));
    let mut ws = BorderlandWorkspace::new();
    ws.share(Some(memo.clone()));
    let mut shared =
        |budget: &Budget| borderland::repair(&mut ws, g, &diff, &path, t, &opts, budget);
    // Out of budget first, alone and shared alike.
    assert_eq!(shared(&tight), alone(&tight));
    // Then with all it needs, and again from the memo.
    assert_eq!(shared(&Budget::unlimited()).unwrap().path, full.path);
    let again = shared(&Budget::unlimited()).unwrap();
    assert_eq!(again.path, full.path);
    assert!(again.report.shared > 0, "{:?}", again.report);
    // A stored answer that needed more than the budget is not given.
    assert_eq!(shared(&tight), alone(&tight));
}
