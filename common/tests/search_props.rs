//! Property tests of the planning core (issue 2): riskA*, A*, RA* and post-optimization on
//! random risk grids with random no-fly blocks (up to 40 x 40 cells), random start and goal.
//!
//! The oracle is an independent, deliberately simple Dijkstra written here (its own move
//! rules, its own costs), so that a bug shared by every mode of the engine (a wrong move rule,
//! a wrong edge cost) is still caught.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use common::grid::{Cell, Point, RiskGrid};
use common::landmarks::Landmarks;
use common::los::{exact_cost, segment_is_clear};
use common::path::{Polyline, grid_path_metrics, polyline_metrics, validate_grid_path};
use common::postopt::{LosCost, post_optimize};
use common::search::{
    Algorithm, Budget, Everywhere, FnRegion, PlanError, PlanOptions, Region, Searcher, Window, plan,
};
use proptest::prelude::*;

/// One random planning problem.
#[derive(Debug, Clone)]
struct Case {
    grid: RiskGrid,
    start: Cell,
    goal: Cell,
}

/// Grids 2..=40 cells a side; risk-costs either continuous or quantized to four levels (many
/// exact ties, which exercise the tie-break and equal-cost alternatives); up to 12 random
/// rectangular no-fly blocks; start and goal forced flyable.
fn case() -> impl Strategy<Value = Case> {
    (2u32..=40, 2u32..=40)
        .prop_flat_map(|(w, h)| {
            let n = (w * h) as usize;
            (
                Just(w),
                Just(h),
                prop::collection::vec(0.0f32..0.999, n),
                any::<bool>(),
                prop::collection::vec((0..w, 0..h, 1..=w.min(12), 1..=h.min(12)), 0..12),
                (0..w, 0..h),
                (0..w, 0..h),
                prop::sample::select(vec![1.0, 5.0, 0.25]),
            )
        })
        .prop_map(|(w, h, mut v, quantize, blocks, s, g, cs)| {
            if quantize {
                for x in &mut v {
                    *x = 0.1 + 0.25 * (*x * 3.99).floor();
                }
            }
            for (x0, y0, bw, bh) in blocks {
                for y in y0..(y0 + bh).min(h) {
                    for x in x0..(x0 + bw).min(w) {
                        v[(y * w + x) as usize] = 1.0;
                    }
                }
            }
            let start = Cell::new(s.0, s.1);
            let goal = Cell::new(g.0, g.1);
            for c in [start, goal] {
                let i = (c.y * w + c.x) as usize;
                if v[i] >= 1.0 {
                    v[i] = 0.3;
                }
            }
            Case {
                grid: RiskGrid::new(w, h, cs, 0.01, v).unwrap(),
                start,
                goal,
            }
        })
}

#[derive(Clone, Copy, PartialEq)]
struct Entry(f64, u32);
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Entry {
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
    }
}

/// Which cost the oracle minimizes.
#[derive(Clone, Copy)]
enum Metric {
    /// Eq. 8-9: (r(a) + r(b)) / 2 * dist.
    Risk,
    /// Euclidean length.
    Length,
}

/// Reference Dijkstra: 8-connected, no-fly closed, diagonal only if both side cells are
/// flyable; the target cell must be allowed by `allow`. Returns the optimal cost.
fn oracle(
    g: &RiskGrid,
    s: Cell,
    t: Cell,
    metric: Metric,
    allow: impl Fn(Cell) -> bool,
) -> Option<f64> {
    let (w, h) = (g.width() as i64, g.height() as i64);
    let flyable = |x: i64, y: i64| {
        x >= 0 && y >= 0 && x < w && y < h && !g.is_no_fly(Cell::new(x as u32, y as u32))
    };
    let mut dist = vec![f64::INFINITY; g.len()];
    let mut heap = BinaryHeap::new();
    dist[g.index(s)] = 0.0;
    heap.push(Entry(0.0, g.index(s) as u32));
    while let Some(Entry(d, i)) = heap.pop() {
        let a = g.cell_of(i as usize);
        if a == t {
            return Some(d);
        }
        if d > dist[i as usize] {
            continue;
        }
        for dy in -1i64..=1 {
            for dx in -1i64..=1 {
                let (nx, ny) = (a.x as i64 + dx, a.y as i64 + dy);
                if (dx, dy) == (0, 0) || !flyable(nx, ny) {
                    continue;
                }
                if dx != 0 && dy != 0 && !(flyable(nx, a.y as i64) && flyable(a.x as i64, ny)) {
                    continue;
                }
                let b = Cell::new(nx as u32, ny as u32);
                if !allow(b) {
                    continue;
                }
                let len = g.cell_size_m() * ((dx * dx + dy * dy) as f64).sqrt();
                let c = match metric {
                    Metric::Risk => 0.5 * (g.risk(a) + g.risk(b)) * len,
                    Metric::Length => len,
                };
                let j = g.index(b);
                if d + c < dist[j] {
                    dist[j] = d + c;
                    heap.push(Entry(d + c, j as u32));
                }
            }
        }
    }
    None
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-12)
}

fn run(c: &Case, o: &PlanOptions) -> Result<common::GridPath, PlanError> {
    plan(&c.grid, c.start, c.goal, o, &Budget::unlimited())
}

/// Asserts everything a returned grid path must satisfy.
fn check_grid_path(c: &Case, p: &common::GridPath) -> Result<(), TestCaseError> {
    prop_assert_eq!(validate_grid_path(&c.grid, &p.cells), Ok(()));
    prop_assert_eq!(p.cells.first(), Some(&c.start));
    prop_assert_eq!(p.cells.last(), Some(&c.goal));
    let (cost, len) = grid_path_metrics(&c.grid, &p.cells);
    prop_assert!(close(p.cost, cost, 1e-12), "{} vs {}", p.cost, cost);
    prop_assert!(close(p.length_m, len, 1e-12));
    Ok(())
}

/// Every segment sampled at <= 1/8 cell: no sample falls in a no-fly cell or off the map.
fn samples_clear(g: &RiskGrid, pts: &[Point]) -> bool {
    let step = g.cell_size_m() / 8.0;
    pts.windows(2).all(|s| {
        let n = ((s[0].dist(s[1]) / step).ceil() as usize).max(1);
        (0..=n).all(|i| {
            g.cell_at(s[0].lerp(s[1], i as f64 / n as f64))
                .is_some_and(|c| !g.is_no_fly(c))
        })
    })
}

fn check_post_opt(
    c: &Case,
    p: &common::GridPath,
    mode: LosCost,
) -> Result<Polyline, TestCaseError> {
    let wps = p.waypoints(&c.grid);
    let po = post_optimize(&c.grid, &wps, mode);
    prop_assert!(
        po.cost <= p.cost * (1.0 + 1e-9) + 1e-12,
        "{mode:?}: post-opt cost {} > grid cost {}",
        po.cost,
        p.cost
    );
    prop_assert_eq!(po.points.first(), wps.first());
    prop_assert_eq!(po.points.last(), wps.last());
    prop_assert!(po.is_clear(&c.grid), "{mode:?}: polyline touches no-fly");
    prop_assert!(
        samples_clear(&c.grid, &po.points),
        "{mode:?}: a sample is no-fly"
    );
    prop_assert!(
        po.points
            .windows(2)
            .all(|s| segment_is_clear(&c.grid, s[0], s[1]))
    );
    let (cost, len) = polyline_metrics(&c.grid, &po.points).unwrap();
    prop_assert!(close(po.cost, cost, 1e-12) && close(po.length_m, len, 1e-12));
    prop_assert!(po.length_m + 1e-9 >= wps[0].dist(*wps.last().unwrap()));
    Ok(po)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    /// riskA* with k <= 1 is optimal: same cost as Dijkstra (k = 0) and as the oracle; the
    /// path is valid; the search's own g at the goal equals the recomputed Eq. 8-9 integral;
    /// unreachable goals are NoPath for every k and for the oracle.
    #[test]
    fn riskastar_is_optimal_and_valid(c in case()) {
        let want = oracle(&c.grid, c.start, c.goal, Metric::Risk, |_| true);
        let mut s = Searcher::new();
        let mut costs = vec![];
        for k in [0.0, 0.5, 0.75, 1.0] {
            let r = s.search(&c.grid, c.start, c.goal, &PlanOptions::riskastar(k), &Everywhere,
                             &Budget::unlimited());
            match (&r, want) {
                (Ok(p), Some(w)) => {
                    check_grid_path(&c, p)?;
                    prop_assert!(close(p.cost, w, 1e-9), "k={}: {} vs oracle {}", k, p.cost, w);
                    let g = s.last_goal_g().unwrap();
                    prop_assert!(close(g, p.cost, 1e-9), "k={}: search g {} vs Eq. 8-9 {}",
                                 k, g, p.cost);
                    costs.push(p.cost);
                }
                (Err(PlanError::NoPath { .. }), None) => {}
                _ => prop_assert!(false, "k={}: {:?} but oracle says {:?}", k, r, want),
            }
        }
        for &x in &costs {
            prop_assert!(close(x, costs[0], 1e-9), "k differs from Dijkstra: {:?}", costs);
        }
    }

    /// riskA* guided by landmark bounds (beyond the paper) is optimal like Eq. 11 alone, on
    /// the map the landmarks were built on and on a later map whose risk-costs only rose
    /// (random cells raised, some to no-fly), for every k <= 1; paths valid; NoPath exactly
    /// when the oracle finds none.
    #[test]
    fn landmark_guided_riskastar_is_optimal_and_valid(
        c in case(),
        count in 1usize..=8,
        raises in prop::collection::vec((0u32..40, 0u32..40, 0.0f32..1.0), 0..30),
    ) {
        let lm = Landmarks::build(&c.grid, count).unwrap();
        let mut raised = c.grid.clone();
        for (x, y, r) in raises {
            let cell = Cell::new(x % raised.width(), y % raised.height());
            if cell == c.start || cell == c.goal {
                continue;
            }
            let v = raised.risk(cell) as f32;
            raised.set(cell, v.max(r)).unwrap();
        }
        prop_assert!(lm.admissible_on(&raised));
        let mut s = Searcher::new();
        for grid in [&c.grid, &raised] {
            let case = Case { grid: grid.clone(), start: c.start, goal: c.goal };
            let want = oracle(grid, c.start, c.goal, Metric::Risk, |_| true);
            for k in [0.0, 0.75, 1.0] {
                let o = PlanOptions::riskastar(k);
                let r = s.search_guided(grid, c.start, c.goal, &o, &Everywhere,
                                        &Budget::unlimited(), &lm);
                match (&r, want) {
                    (Ok(p), Some(w)) => {
                        check_grid_path(&case, p)?;
                        prop_assert!(close(p.cost, w, 1e-9), "k={}: {} vs oracle {}", k, p.cost, w);
                    }
                    (Err(PlanError::NoPath { .. }), None) => {}
                    _ => prop_assert!(false, "k={}: {:?} but oracle says {:?}", k, r, want),
                }
            }
        }
        // Only riskA* takes landmark bounds.
        let astar = s.search_guided(&c.grid, c.start, c.goal, &PlanOptions::astar(), &Everywhere,
                                    &Budget::unlimited(), &lm);
        prop_assert!(matches!(astar, Err(PlanError::BadOption(_))), "{:?}", astar);
    }

    /// A* finds a shortest path (oracle on length), RA* a valid path; both are valid, never
    /// cheaper in risk than riskA*, and share its reachability.
    #[test]
    fn baselines_are_valid(c in case()) {
        let best = run(&c, &PlanOptions::riskastar(1.0));
        let shortest = oracle(&c.grid, c.start, c.goal, Metric::Length, |_| true);
        for o in [PlanOptions::astar(), PlanOptions::rastar(),
                  PlanOptions { ra_weight: 4.0, ..PlanOptions::rastar() }] {
            let r = run(&c, &o);
            match (&r, &best) {
                (Ok(p), Ok(b)) => {
                    check_grid_path(&c, p)?;
                    prop_assert!(p.cost >= b.cost * (1.0 - 1e-9));
                    prop_assert!(p.length_m >= shortest.unwrap() * (1.0 - 1e-9));
                    if o.algorithm == Algorithm::AStar {
                        prop_assert!(close(p.length_m, shortest.unwrap(), 1e-9));
                    }
                }
                (Err(PlanError::NoPath { .. }), Err(PlanError::NoPath { .. })) => {}
                _ => prop_assert!(false, "{:?}: {:?} vs riskA* {:?}", o.algorithm, r, best),
            }
        }
    }

    /// Post-optimization (both cost modes) never raises cost, keeps both endpoints, and its
    /// polyline touches no no-fly cell, by the exact check and by dense sampling.
    #[test]
    fn post_optimization_is_safe_and_never_worse(c in case()) {
        for o in [PlanOptions::riskastar(0.75), PlanOptions::astar(), PlanOptions::rastar()] {
            if let Ok(p) = run(&c, &o) {
                for mode in [LosCost::Exact, LosCost::Sampled] {
                    check_post_opt(&c, &p, mode)?;
                }
            }
        }
    }

    /// The exact line integral of a move between adjacent cell centres is Eq. 9.
    #[test]
    fn exact_cost_of_a_grid_move_is_eq9(c in case(), dir in 0usize..8) {
        const D: [(i64, i64); 8] = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)];
        let (dx, dy) = D[dir];
        let a = c.start;
        let (bx, by) = (a.x as i64 + dx, a.y as i64 + dy);
        prop_assume!(c.grid.contains(bx, by));
        let b = Cell::new(bx as u32, by as u32);
        let d = c.grid.cell_size_m() * ((dx * dx + dy * dy) as f64).sqrt();
        let want = 0.5 * (c.grid.risk(a) + c.grid.risk(b)) * d;
        let got = exact_cost(&c.grid, c.grid.cell_center(a), c.grid.cell_center(b)).unwrap();
        prop_assert!(close(got, want, 1e-12), "{} vs {}", got, want);
    }

    /// A search confined to a window (as Borderland runs it) stays inside it and is optimal
    /// within it; an `FnRegion` equal to the window gives the same cost.
    #[test]
    fn window_search_is_confined_and_optimal(c in case(), m in 0u32..4) {
        let (s, t) = (c.start, c.goal);
        let win = Window {
            x0: s.x.min(t.x).saturating_sub(m),
            y0: s.y.min(t.y).saturating_sub(m),
            x1: (s.x.max(t.x) + m).min(c.grid.width() - 1),
            y1: (s.y.max(t.y) + m).min(c.grid.height() - 1),
        };
        let want = oracle(&c.grid, s, t, Metric::Risk, |b| win.allows(b.x, b.y));
        let mut se = Searcher::new();
        let o = PlanOptions::riskastar(1.0);
        let r = se.search(&c.grid, s, t, &o, &win, &Budget::unlimited());
        let f = FnRegion(|x, y| win.allows(x, y));
        let r2 = se.search(&c.grid, s, t, &o, &f, &Budget::unlimited());
        match (&r, want) {
            (Ok(p), Some(w)) => {
                check_grid_path(&c, p)?;
                prop_assert!(p.cells.iter().all(|c| win.allows(c.x, c.y)));
                prop_assert!(close(p.cost, w, 1e-9));
                prop_assert!(close(r2.unwrap().cost, w, 1e-9));
            }
            (Err(PlanError::NoPath { .. }), None) => {
                prop_assert!(matches!(r2, Err(PlanError::NoPath { .. })), "FnRegion: {:?}", r2);
            }
            _ => prop_assert!(false, "{:?} vs oracle {:?}", r, want),
        }
    }

    /// A reused searcher answers exactly like a fresh one, and a budget is respected.
    #[test]
    fn reuse_and_budget(a in case(), b in case(), max in 1u64..200) {
        let o = PlanOptions::riskastar(0.75);
        let mut s = Searcher::new();
        let _ = s.search(&a.grid, a.start, a.goal, &o, &Everywhere, &Budget::unlimited());
        let reused = s.search(&b.grid, b.start, b.goal, &o, &Everywhere, &Budget::unlimited());
        let fresh = run(&b, &o);
        prop_assert_eq!(&reused, &fresh);
        let _ = s.search(&b.grid, b.start, b.goal, &o, &Everywhere, &Budget::unlimited());
        let again = s.search(&b.grid, b.start, b.goal, &o, &Everywhere, &Budget::unlimited());
        prop_assert_eq!(&again, &fresh);
        match s.search(&b.grid, b.start, b.goal, &o, &Everywhere, &Budget::expansions(max)) {
            Ok(p) => {
                prop_assert!(p.expanded <= max);
                prop_assert_eq!(Ok(p), fresh);
            }
            Err(PlanError::BudgetExhausted { expanded }) => {
                prop_assert_eq!(expanded, max);
                prop_assert!(fresh.map_or(true, |p| p.expanded >= max));
            }
            Err(e) => prop_assert!(matches!(e, PlanError::NoPath { .. }), "{}", e),
        }
    }
}
