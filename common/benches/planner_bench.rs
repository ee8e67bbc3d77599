//! Planning-core speed benchmark (issue 2, "Speed").
//!
//! Compares our riskA* (k = 1) with the `pathfinding` crate's `astar` under the SAME cost
//! model (Eq. 8-9 trapezoid on f64, wrapped in a totally ordered newtype, no integer scaling),
//! the SAME admissible heuristic (Eq. 11 with the map's r_c,min, k = 1, h(goal) = 0), the SAME
//! move rules (8-connected, no-fly closed, no corner cutting) and the SAME queries, and checks
//! on every query that both return the same optimal cost (1e-9 relative). It also measures the
//! absolute targets of issue 2, the cost of post-optimization relative to the search, and what
//! the flight clearance costs against the paper's post-optimization and smoothing.
//!
//! Run: `cargo bench -p riskplan-common --bench planner_bench` (add `-- --quick` for a short
//! run). Times are wall-clock, best of several repetitions (the machine is shared), printed as
//! Markdown tables for `docs/benchmarks.md`. Under `cargo test --all-targets` (no `--bench`
//! flag) it makes a quick run with one repetition: the cost checks still assert.

use std::hint::black_box;
use std::time::{Duration, Instant};

use common::grid::{Cell, Point, RiskGrid};
use common::landmarks::Landmarks;
use common::postopt::{LosCost, post_optimize, post_optimize_with_clearance};
use common::riskmodel::city::{CityParams, builtin_city};
use common::rng::SplitMix64;
use common::search::{
    Budget, Everywhere, PlanError, PlanOptions, Searcher, cell_distance, risk_heuristic,
};
use common::smooth::{
    FLIGHT_SAMPLE_STEP_M, SmoothOptions, SmoothTuning, Trajectory, flight_clearance_m,
    smooth_path_with,
};
use pathfinding::num_traits::Zero;
use pathfinding::prelude::astar;

/// The Moving AI maps; `RISKPLAN_MOVINGAI_DIR` overrides the checkout-relative default.
fn movingai_dir() -> String {
    std::env::var("RISKPLAN_MOVINGAI_DIR").unwrap_or_else(|_| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data/movingai").to_string()
    })
}

/// f64 with a total order, so that `pathfinding` can use the exact Eq. 9 costs.
#[derive(Debug, Clone, Copy)]
struct Cost(f64);
impl PartialEq for Cost {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == std::cmp::Ordering::Equal
    }
}
impl Eq for Cost {}
impl PartialOrd for Cost {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Cost {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&o.0)
    }
}
impl std::ops::Add for Cost {
    type Output = Cost;
    fn add(self, o: Cost) -> Cost {
        Cost(self.0 + o.0)
    }
}
impl Zero for Cost {
    fn zero() -> Self {
        Cost(0.0)
    }
    fn is_zero(&self) -> bool {
        self.0 == 0.0
    }
}

type Query = (Cell, Cell);

/// riskA* with k = 1 expressed for `pathfinding::astar` on cell indices.
fn pathfinding_riskastar(grid: &RiskGrid, start: Cell, goal: Cell) -> Option<f64> {
    let w = grid.width() as i64;
    let h = grid.height() as i64;
    let v = grid.values();
    let cs = grid.cell_size_m();
    let r_min = grid.min_flyable_risk();
    let gi = grid.index(goal) as u32;
    let r_goal = grid.risk(goal);
    const DIRS: [(i64, i64); 8] = [
        (1, 0),
        (-1, 0),
        (0, 1),
        (0, -1),
        (1, 1),
        (1, -1),
        (-1, 1),
        (-1, -1),
    ];
    let successors = |&i: &u32| {
        let x = i as i64 % w;
        let y = i as i64 / w;
        let ra = v[i as usize] as f64;
        DIRS.iter().filter_map(move |&(dx, dy)| {
            let (nx, ny) = (x + dx, y + dy);
            if nx < 0 || ny < 0 || nx >= w || ny >= h {
                return None;
            }
            let ni = (ny * w + nx) as usize;
            if v[ni] >= 1.0 {
                return None;
            }
            let d = if dx != 0 && dy != 0 {
                if v[(y * w + nx) as usize] >= 1.0 || v[(ny * w + x) as usize] >= 1.0 {
                    return None;
                }
                cs * std::f64::consts::SQRT_2
            } else {
                cs
            };
            Some((ni as u32, Cost(0.5 * (ra + v[ni] as f64) * d)))
        })
    };
    let (gx, gy) = (goal.x as i64, goal.y as i64);
    let heuristic = |&i: &u32| {
        if i == gi {
            return Cost(0.0);
        }
        let (x, y) = (i as i64 % w, i as i64 / w);
        let d = cell_distance(x - gx, y - gy, cs);
        Cost(risk_heuristic(v[i as usize] as f64, r_goal, d, cs, r_min))
    };
    astar(&(grid.index(start) as u32), successors, heuristic, |&i| {
        i == gi
    })
    .map(|(_, c)| c.0)
}

fn ours(s: &mut Searcher, grid: &RiskGrid, q: Query, k: f64) -> Option<(f64, u64)> {
    ours_guided(s, grid, q, k, None)
}

/// riskA* (k) on one query, guided by `lm` when given: `(cost, expanded)`, `None` without a
/// path.
fn ours_guided(
    s: &mut Searcher,
    grid: &RiskGrid,
    q: Query,
    k: f64,
    lm: Option<&Landmarks>,
) -> Option<(f64, u64)> {
    let o = PlanOptions::riskastar(k);
    let (region, budget) = (&Everywhere, &Budget::unlimited());
    let r = match lm {
        Some(lm) => s.search_guided(grid, q.0, q.1, &o, region, budget, lm),
        None => s.search(grid, q.0, q.1, &o, region, budget),
    };
    match r {
        Ok(p) => Some((p.cost, p.expanded)),
        Err(PlanError::NoPath { .. }) => None,
        Err(e) => panic!("query {q:?}: {e}"),
    }
}

/// A tiny Moving AI `.map` reader (flyable `.`, `G`, `S`, uniform risk 0.5, 1 m cells).
fn load_movingai(name: &str) -> RiskGrid {
    let path = format!("{}/{name}", movingai_dir());
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let mut lines = text.lines();
    let mut w = 0;
    let mut h = 0;
    for l in lines.by_ref() {
        let mut it = l.split_whitespace();
        match (it.next(), it.next()) {
            (Some("height"), Some(v)) => h = v.parse().unwrap(),
            (Some("width"), Some(v)) => w = v.parse().unwrap(),
            (Some("map"), _) => break,
            _ => {}
        }
    }
    let mut vals = Vec::with_capacity(w * h);
    for l in lines.take(h) {
        let l = l.trim_end_matches('\r');
        assert_eq!(l.len(), w, "{path}: row width");
        vals.extend(l.bytes().map(|b| match b {
            b'.' | b'G' | b'S' => 0.5f32,
            _ => 1.0,
        }));
    }
    RiskGrid::new(w as u32, h as u32, 1.0, 0.01, vals).unwrap()
}

fn load_scen(name: &str) -> Vec<Query> {
    let path = format!("{}/{name}", movingai_dir());
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    text.lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            if f.len() < 9 {
                return None;
            }
            let n = |i: usize| f[i].parse::<u32>().ok();
            Some((Cell::new(n(4)?, n(5)?), Cell::new(n(6)?, n(7)?)))
        })
        .collect()
}

/// A random city-like risk grid: per-cell noise over a low base, random rectangular districts
/// of higher risk, and random rectangular no-fly blocks covering about `no_fly` of the map.
fn random_grid(w: u32, h: u32, seed: u64, no_fly: f64) -> RiskGrid {
    let mut rng = SplitMix64::new(seed);
    let n = (w * h) as usize;
    let mut v: Vec<f32> = (0..n).map(|_| rng.range_f64(0.02, 0.15) as f32).collect();
    let rect = |rng: &mut SplitMix64, max: u32| {
        let rw = 2 + rng.below(max as u64) as u32;
        let rh = 2 + rng.below(max as u64) as u32;
        let x0 = rng.below(w as u64) as u32;
        let y0 = rng.below(h as u64) as u32;
        (x0, y0, (x0 + rw).min(w), (y0 + rh).min(h))
    };
    let districts = (n / 300).max(1);
    for _ in 0..districts {
        let (x0, y0, x1, y1) = rect(&mut rng, (w.min(h) / 8).max(2));
        let level = rng.range_f64(0.1, 0.9);
        for y in y0..y1 {
            for x in x0..x1 {
                let i = (y * w + x) as usize;
                v[i] = v[i].max((level + rng.range_f64(-0.05, 0.05)) as f32);
            }
        }
    }
    let target = (n as f64 * no_fly) as usize;
    let mut blocked = 0;
    while blocked < target {
        let (x0, y0, x1, y1) = rect(&mut rng, (w.min(h) / 16).max(2));
        for y in y0..y1 {
            for x in x0..x1 {
                let i = (y * w + x) as usize;
                if v[i] < 1.0 {
                    v[i] = 1.0;
                    blocked += 1;
                }
            }
        }
    }
    RiskGrid::new(w, h, 5.0, 0.01, v).unwrap()
}

fn random_queries(grid: &RiskGrid, n: usize, seed: u64) -> Vec<Query> {
    let mut rng = SplitMix64::new(seed);
    let cell = |rng: &mut SplitMix64| loop {
        let c = Cell::new(
            rng.below(grid.width() as u64) as u32,
            rng.below(grid.height() as u64) as u32,
        );
        if !grid.is_no_fly(c) {
            return c;
        }
    };
    (0..n).map(|_| (cell(&mut rng), cell(&mut rng))).collect()
}

/// Best-of-`reps` wall time of `f`.
/// The waypoints of the riskA* (k = 1) grid paths of `qs` (queries without a path left out),
/// the inputs of the post-optimization parts.
fn grid_paths(s: &mut Searcher, g: &RiskGrid, qs: &[Query]) -> Vec<Vec<Point>> {
    let o = PlanOptions::riskastar(1.0);
    qs.iter()
        .filter_map(|&q| {
            s.search(g, q.0, q.1, &o, &Everywhere, &Budget::unlimited())
                .ok()
        })
        .map(|p| p.waypoints(g))
        .collect()
}

fn best_of(reps: usize, mut f: impl FnMut()) -> Duration {
    (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed()
        })
        .min()
        .unwrap()
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

struct Row {
    name: String,
    queries: usize,
    ours_ms: f64,
    pf_ms: f64,
    expanded: u64,
}

/// Runs both planners on the same queries, checks equal costs, returns per-query times.
fn compare(name: &str, grid: &RiskGrid, queries: &[Query], reps: usize) -> Row {
    let mut s = Searcher::new();
    let mut costs = Vec::with_capacity(queries.len());
    let mut expanded = 0;
    for &q in queries {
        let r = ours(&mut s, grid, q, 1.0);
        expanded += r.map_or(0, |r| r.1);
        costs.push(r.map(|r| r.0));
    }
    let check = !std::env::args().any(|a| a == "--ours-only");
    for (&q, &c) in queries.iter().zip(&costs).filter(|_| check) {
        let p = pathfinding_riskastar(grid, q.0, q.1);
        match (c, p) {
            (Some(a), Some(b)) => assert!(
                (a - b).abs() <= 1e-9 * a.max(b).max(1.0),
                "{name} {q:?}: ours {a} vs pathfinding {b}"
            ),
            (None, None) => {}
            _ => panic!("{name} {q:?}: reachability differs: {c:?} vs {p:?}"),
        }
    }
    // Per query, the best of `reps` runs of each planner (interleaved), summed: robust
    // against the other jobs of a shared machine descheduling us in the middle of a run.
    let ours_only = std::env::args().any(|a| a == "--ours-only");
    let mut ours_t = Duration::ZERO;
    let mut pf_t = Duration::ZERO;
    for &q in queries {
        let mut best_ours = Duration::MAX;
        let mut best_pf = Duration::MAX;
        for _ in 0..reps {
            best_ours = best_ours.min(best_of(1, || {
                black_box(ours(&mut s, grid, q, 1.0));
            }));
            if !ours_only {
                best_pf = best_pf.min(best_of(1, || {
                    black_box(pathfinding_riskastar(grid, q.0, q.1));
                }));
            }
        }
        ours_t += best_ours;
        pf_t += if ours_only { Duration::ZERO } else { best_pf };
    }
    let nq = queries.len();
    Row {
        name: name.to_string(),
        queries: nq,
        ours_ms: ms(ours_t) / nq as f64,
        pf_ms: ms(pf_t) / nq as f64,
        expanded: expanded / nq as u64,
    }
}

/// The parts `--only` selects.
const PARTS: [&str; 10] = [
    "paris",
    "512",
    "339",
    "city",
    "1k",
    "alt",
    "ra",
    "post",
    "po",
    "clearance",
];

const USAGE: &str = "usage: planner_bench --bench [--quick] [--only PART] [--reps N] \
[--instance TEXT] [--ours-only]
  --quick          a short run (200 Paris scenarios, fewer queries, 3 repetitions)
  --only PART      one part: paris|512|339|city|1k|alt|ra|post|po|clearance
  --reps N         repetitions per query (default 7, 3 with --quick)
  --instance TEXT  with --only alt: the instances whose name contains TEXT
  --ours-only      time our planner alone, without the cost check against pathfinding
Run through `cargo bench -p riskplan-common --bench planner_bench -- [FLAGS]`.";

/// The command line. `cargo bench` passes `--bench`; without it (`cargo test
/// --all-targets`) the bench makes a quick run with one repetition, and ignores the
/// arguments meant for a test harness.
#[derive(Debug)]
struct Args {
    under_test: bool,
    quick: bool,
    only: Option<String>,
    reps: Option<usize>,
    instance: Option<String>,
}

fn parse_args(args: &[String]) -> Result<Option<Args>, String> {
    let under_test = !args.iter().any(|a| a == "--bench");
    let mut out = Args {
        under_test,
        quick: under_test,
        only: None,
        reps: None,
        instance: None,
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = |flag: &str| {
            it.next()
                .cloned()
                .ok_or_else(|| format!("{flag} needs a value"))
        };
        match a.as_str() {
            "--help" | "-h" => return Ok(None),
            "--bench" | "--ours-only" => {}
            "--quick" => out.quick = true,
            "--only" => {
                let v = value("--only")?;
                if !PARTS.contains(&v.as_str()) {
                    return Err(format!(
                        "--only {v:?}: no such part (one of {})",
                        PARTS.join("|")
                    ));
                }
                out.only = Some(v);
            }
            "--reps" => {
                let v = value("--reps")?;
                match v.parse::<usize>() {
                    Ok(n) if n >= 1 => out.reps = Some(n),
                    _ => return Err(format!("--reps {v:?}: want a whole number >= 1")),
                }
            }
            "--instance" => out.instance = Some(value("--instance")?),
            other if !under_test => return Err(format!("unknown argument {other:?}")),
            _ => {}
        }
    }
    Ok(Some(out))
}

fn main() {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let args = match parse_args(&argv) {
        Ok(Some(a)) => a,
        Ok(None) => {
            println!("{USAGE}");
            return;
        }
        Err(e) => {
            eprintln!("planner_bench: {e}\n{USAGE}");
            std::process::exit(2);
        }
    };
    let under_test = args.under_test;
    let quick = args.quick;
    let only = args.only.clone();
    let on = |part: &str| only.as_deref().is_none_or(|o| o == part);
    let reps = args.reps.unwrap_or(if under_test {
        1
    } else if quick {
        3
    } else {
        7
    });
    println!("# riskplan planning-core benchmark (riskA* k = 1 vs pathfinding::astar)\n");

    // Paris_1_256, uniform risk 0.5, every scenario of the .scen file.
    let paris = load_movingai("Paris_1_256.map");
    let mut pq = load_scen("Paris_1_256.map.scen");
    if quick {
        pq.truncate(200);
    }
    // 512 x 512 random risk grid with no-fly blocks.
    let g512 = random_grid(512, 512, 512, 0.12);
    let q512 = random_queries(&g512, if quick { 20 } else { 100 }, 1);
    // 339 x 131 random risk grids (the paper's larger map size).
    let n339 = if quick { 3 } else { 10 };
    let g339: Vec<(RiskGrid, Vec<Query>)> = (0..n339)
        .map(|seed| {
            let g = random_grid(339, 131, 1000 + seed, 0.12);
            let q = random_queries(&g, 100, seed);
            (g, q)
        })
        .collect();
    // 1000 x 1000: queries across the grid (near one corner to near the opposite one).
    let g1k = random_grid(1000, 1000, 1_000_000, 0.12);
    let pick = |x: u32, y: u32| -> Cell {
        (0..1000)
            .map(|d| Cell::new((x + d) % 1000, y))
            .find(|&c| !g1k.is_no_fly(c))
            .unwrap()
    };
    let q1k: Vec<Query> = vec![
        (pick(2, 2), pick(990, 997)),
        (pick(2, 997), pick(990, 2)),
        (pick(2, 500), pick(990, 500)),
        (pick(500, 2), pick(500, 997)),
    ];

    // The project's own built-in city (seeded synthetic town, riskmodel::city) cut at the
    // paper's larger map size, 339 x 131 cells of 5 m: the kind of map the service plans on.
    let city = builtin_city(&CityParams {
        width_m: 339.0 * 5.0,
        height_m: 131.0 * 5.0,
        cell_size_m: 5.0,
        ..CityParams::default()
    })
    .risk_grid();
    let qcity = random_queries(&city, if quick { 100 } else { 500 }, 77);

    let mut rows: Vec<(&str, Row)> = Vec::new();
    if on("paris") {
        rows.push((
            "paris",
            compare("Paris_1_256 (uniform 0.5)", &paris, &pq, reps),
        ));
    }
    if on("512") {
        let r = compare("random 512x512 risk, 12% no-fly", &g512, &q512, reps);
        rows.push(("512", r));
    }
    if on("339") {
        let mut acc = Row {
            name: format!("random 339x131 risk, 12% no-fly ({n339} grids)"),
            queries: 0,
            ours_ms: 0.0,
            pf_ms: 0.0,
            expanded: 0,
        };
        for (g, q) in &g339 {
            let r = compare("339x131", g, q, reps);
            acc.queries += r.queries;
            acc.ours_ms += r.ours_ms / n339 as f64;
            acc.pf_ms += r.pf_ms / n339 as f64;
            acc.expanded += r.expanded / n339;
        }
        rows.push(("339", acc));
    }
    if on("city") {
        let name = "built-in city 339x131 (5 m cells)";
        rows.push(("city", compare(name, &city, &qcity, reps)));
    }
    if on("1k") {
        let name = "random 1000x1000 risk, 12% no-fly, across";
        rows.push(("1k", compare(name, &g1k, &q1k, if quick { 1 } else { 3 })));
    }

    if !rows.is_empty() {
        println!(
            "| instance | queries | mean expanded | ours ms/query | pathfinding ms/query | speed-up |"
        );
        println!("|---|---:|---:|---:|---:|---:|");
        for (_, r) in &rows {
            println!(
                "| {} | {} | {} | {:.4} | {:.4} | {:.2}x |",
                r.name,
                r.queries,
                r.expanded,
                r.ours_ms,
                r.pf_ms,
                r.pf_ms / r.ours_ms
            );
        }
        // Targets of issue 2.
        let status = |ok: bool| if ok { "met" } else { "MISSED" };
        println!("\n| target | measured | status |");
        println!("|---|---:|---|");
        let min_ratio = rows
            .iter()
            .map(|(_, r)| r.pf_ms / r.ours_ms)
            .fold(f64::INFINITY, f64::min);
        println!(
            "| >= 3x faster than pathfinding (every instance above) | {min_ratio:.2}x (lowest) | {} |",
            status(min_ratio >= 3.0)
        );
        let get = |k: &str| rows.iter().find(|(n, _)| *n == k).map(|(_, r)| r.ours_ms);
        if let Some(t) = get("339") {
            println!(
                "| <= 0.6 ms/query on 339x131 | {t:.4} ms | {} |",
                status(t <= 0.6)
            );
        }
        if let Some(t) = get("1k") {
            println!(
                "| <= 40 ms for a query across 1000x1000 | {t:.2} ms | {} |",
                status(t <= 40.0)
            );
        }
    }

    // The instances of the landmark and the two post-optimization parts.
    let po_sets: Vec<(&str, &RiskGrid, &[Query])> = vec![
        ("Paris_1_256", &paris, &pq),
        ("random 512x512", &g512, &q512),
        ("random 339x131 (grid 0)", &g339[0].0, &g339[0].1),
        ("built-in city 339x131", &city, &qcity),
        ("random 1000x1000", &g1k, &q1k),
    ];

    // Landmark bounds (common::landmarks, beyond the paper) against Eq. 11 alone, riskA*
    // k = 1 and the paper's k = 0.75, the same queries; equal costs checked on every query.
    if on("alt") {
        println!(
            "\n| instance | k | landmarks | build ms | memory MiB | expanded | Eq. 11 ms/query | guided ms/query | speed-up |"
        );
        println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|");
        // (instance, landmarks, k, guided ms/query) for the target rows.
        let mut guided: Vec<(&str, usize, f64, f64)> = Vec::new();
        // `--instance TEXT` keeps the instances whose name contains TEXT (for profiling).
        let pick = args.instance.clone();
        // Under `cargo test` one landmark count is enough to run the checks.
        let counts: &[usize] = if under_test { &[8] } else { &[8, 16] };
        for &(name, g0, q0) in &po_sets {
            if pick.as_deref().is_some_and(|p| !name.contains(p)) {
                continue;
            }
            // The 339 x 131 row runs over all ten grids (one landmark set each).
            let (name, instances): (&str, Vec<(&RiskGrid, &[Query])>) =
                if name.starts_with("random 339") {
                    let all = g339.iter().map(|(g, q)| (g, q.as_slice())).collect();
                    ("random 339x131 (10 grids)", all)
                } else {
                    (name, vec![(g0, q0)])
                };
            let reps = if name.contains("1000") {
                reps.min(3)
            } else {
                reps
            };
            for &count in counts {
                for k in [1.0, 0.75] {
                    let (mut build, mut mem, mut exp, mut t_eq, mut t_lm, mut nq) = (
                        Duration::ZERO,
                        0usize,
                        (0u64, 0u64),
                        Duration::ZERO,
                        Duration::ZERO,
                        0,
                    );
                    for &(g, qs) in &instances {
                        let t = Instant::now();
                        let lm = Landmarks::build(g, count).expect("landmarks");
                        build += t.elapsed();
                        mem = mem.max(lm.memory_bytes());
                        let mut s = Searcher::new();
                        let run = |s: &mut Searcher, q: Query, guided: bool| {
                            ours_guided(s, g, q, k, guided.then_some(&lm))
                        };
                        for &q in qs {
                            let a = run(&mut s, q, false);
                            let b = run(&mut s, q, true);
                            match (a, b) {
                                (Some(a), Some(b)) => {
                                    assert!(
                                        (a.0 - b.0).abs() <= 1e-9 * a.0.max(1.0),
                                        "{name} {q:?} k {k}: Eq. 11 {} vs guided {}",
                                        a.0,
                                        b.0
                                    );
                                    exp.0 += a.1;
                                    exp.1 += b.1;
                                }
                                (None, None) => {}
                                _ => panic!("{name} {q:?}: reachability differs"),
                            }
                            let (mut be, mut bl) = (Duration::MAX, Duration::MAX);
                            for _ in 0..reps {
                                be = be.min(best_of(1, || {
                                    black_box(run(&mut s, q, false));
                                }));
                                bl = bl.min(best_of(1, || {
                                    black_box(run(&mut s, q, true));
                                }));
                            }
                            t_eq += be;
                            t_lm += bl;
                            nq += 1;
                        }
                    }
                    let n = nq.max(1) as f64;
                    guided.push((name, count, k, ms(t_lm) / n));
                    println!(
                        "| {name} | {k} | {count} | {:.1} | {:.1} | {:.0} -> {:.0} | {:.4} | {:.4} | {:.2}x |",
                        ms(build) / instances.len() as f64,
                        mem as f64 / (1024.0 * 1024.0),
                        exp.0 as f64 / n,
                        exp.1 as f64 / n,
                        ms(t_eq) / n,
                        ms(t_lm) / n,
                        ms(t_eq) / ms(t_lm)
                    );
                }
            }
        }
        // Issue 2's absolute targets with the landmark bounds (k = 1, as the rows above).
        let status = |ok: bool| if ok { "met" } else { "MISSED" };
        println!("\n| target (riskA* k = 1 with landmarks) | landmarks | measured | status |");
        println!("|---|---:|---:|---|");
        for (inst, what, limit) in [
            ("random 339x131", "<= 0.6 ms/query on 339x131", 0.6),
            ("built-in city", "<= 0.6 ms/query on 339x131 (city)", 0.6),
            (
                "random 1000x1000",
                "<= 40 ms for a query across 1000x1000",
                40.0,
            ),
        ] {
            for &(name, count, k, t) in &guided {
                if name.starts_with(inst) && k == 1.0 {
                    println!("| {what} | {count} | {t:.4} ms | {} |", status(t <= limit));
                }
            }
        }
    }

    // The three planners side by side (the shape of the paper's Table 3).
    if on("ra") {
        let sets: [(&str, &RiskGrid, &[Query]); 2] = [
            ("built-in city 339x131", &city, &qcity),
            ("random 339x131 (grid 0)", &g339[0].0, &g339[0].1),
        ];
        println!("\n| map (r_c,min) | algorithm | mean length m | mean cost | mean avg risk |");
        println!("|---|---|---:|---:|---:|");
        for (map, g, qs) in sets {
            for (name, o) in [
                ("A*", PlanOptions::astar()),
                ("RA* (w = 1)", PlanOptions::rastar()),
                ("riskA* k = 0.75", PlanOptions::riskastar(0.75)),
                ("riskA* k = 1", PlanOptions::riskastar(1.0)),
            ] {
                let mut s = Searcher::new();
                let ps: Vec<_> = qs
                    .iter()
                    .filter_map(|&q| {
                        s.search(g, q.0, q.1, &o, &Everywhere, &Budget::unlimited())
                            .ok()
                    })
                    .collect();
                let n = ps.len().max(1) as f64;
                println!(
                    "| {map} ({:.3}) | {name} | {:.1} | {:.2} | {:.4} |",
                    g.min_flyable_risk(),
                    ps.iter().map(|p| p.length_m).sum::<f64>() / n,
                    ps.iter().map(|p| p.cost).sum::<f64>() / n,
                    ps.iter().map(|p| p.avg_risk()).sum::<f64>() / n
                );
            }
        }
    }

    // k = 0.75 (the paper's default) for reference, and post-optimization cost.
    if on("post") {
        println!(
            "\n| instance | riskA* k=0.75 ms/query | k=1 ms/query | post-opt ms/path | post-opt / search (k=1) |"
        );
        println!("|---|---:|---:|---:|---:|");
        for &(name, g, qs) in &po_sets {
            let mut s = Searcher::new();
            let per_query = |s: &mut Searcher, k: f64| -> Duration {
                qs.iter()
                    .map(|&q| {
                        best_of(reps, || {
                            black_box(ours(s, g, q, k));
                        })
                    })
                    .sum()
            };
            let t075 = per_query(&mut s, 0.75);
            let t1 = per_query(&mut s, 1.0);
            let wps = grid_paths(&mut s, g, qs);
            let tpo: Duration = wps
                .iter()
                .map(|w| {
                    best_of(reps, || {
                        drop(black_box(post_optimize(g, w, LosCost::Exact)))
                    })
                })
                .sum();
            let n = qs.len() as f64;
            println!(
                "| {name} | {:.4} | {:.4} | {:.4} | {:.2} |",
                ms(t075) / n,
                ms(t1) / n,
                ms(tpo) / wps.len().max(1) as f64,
                ms(tpo) / ms(t1)
            );
        }
    }

    // Post-optimization alone (no search timed): the paper's Alg. 2 (no clearance) and with
    // the flight clearance, on the grid paths of every instance's queries (k = 1).
    if on("po") {
        println!("\n| instance | paths | post-opt ms/path (clearance 0) | (clearance 1 m) |");
        println!("|---|---:|---:|---:|");
        for &(name, g, qs) in &po_sets {
            let wps = grid_paths(&mut Searcher::new(), g, qs);
            let time = |c: f64| -> Duration {
                wps.iter()
                    .map(|w| {
                        best_of(reps, || {
                            drop(black_box(post_optimize_with_clearance(
                                g,
                                w,
                                LosCost::Exact,
                                c,
                            )))
                        })
                    })
                    .sum()
            };
            let n = wps.len().max(1) as f64;
            println!(
                "| {name} | {} | {:.4} | {:.4} |",
                wps.len(),
                ms(time(0.0)) / n,
                ms(time(1.0)) / n
            );
        }
    }

    // The flight clearance (beyond the paper) against the paper's post-optimization and
    // smoothing, which only forbid touching a no-fly cell: what the room costs in path cost,
    // length, published curves and time, and how many of the paper's curves pass closer.
    if on("clearance") {
        println!(
            "\n| instance | paths | clearance m | PO cost ratio | PO length ratio | curves paper / ours | paper curves closer than the clearance | curve cost ratio | smoothing time ratio |"
        );
        println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|");
        let sets: Vec<(&str, &RiskGrid, &[Query])> = vec![
            ("built-in city 339x131", &city, &qcity),
            ("random 339x131 (grid 0)", &g339[0].0, &g339[0].1),
            ("random 512x512", &g512, &q512),
        ];
        let sopts = SmoothOptions::new(10.0, 5.0);
        for (name, g, qs) in sets {
            let qs = &qs[..qs.len().min(if quick { 40 } else { usize::MAX })];
            let c = flight_clearance_m(g);
            let mut s = Searcher::new();
            let wps: Vec<_> = qs
                .iter()
                .filter_map(|&q| {
                    let o = PlanOptions::default();
                    s.search(g, q.0, q.1, &o, &Everywhere, &Budget::unlimited())
                        .ok()
                })
                .map(|p| p.waypoints(g))
                .collect();
            let publish = |t: Trajectory| {
                (t.is_clear(g) && t.is_clear_as_flown(g, FLIGHT_SAMPLE_STEP_M)).then_some(t)
            };
            let (mut cost_r, mut len_r, mut n_po) = (0.0, 0.0, 0usize);
            let (mut curves_paper, mut curves_ours, mut closer) = (0usize, 0usize, 0usize);
            let (mut ccost_r, mut n_cc) = (0.0, 0usize);
            let (mut t_paper, mut t_ours) = (Duration::ZERO, Duration::ZERO);
            for w in &wps {
                let paper = post_optimize(g, w, LosCost::Exact);
                let ours = post_optimize_with_clearance(g, w, LosCost::Exact, c);
                if paper.cost > 0.0 && paper.length_m > 0.0 {
                    cost_r += ours.cost / paper.cost;
                    len_r += ours.length_m / paper.length_m;
                    n_po += 1;
                }
                let tun0 = SmoothTuning::default();
                let tun1 = SmoothTuning {
                    clearance_m: c,
                    ..SmoothTuning::default()
                };
                let mut r0 = None;
                let mut r1 = None;
                t_paper += best_of(reps, || {
                    r0 = smooth_path_with(g, &paper.points, &sopts, &tun0).ok();
                });
                t_ours += best_of(reps, || {
                    r1 = smooth_path_with(g, &ours.points, &sopts, &tun1).ok();
                });
                let (r0, r1) = (r0.and_then(publish), r1.and_then(publish));
                if let Some(t) = &r0 {
                    curves_paper += 1;
                    if !t.keeps_room(g, c) {
                        closer += 1;
                    }
                }
                if let Some(t) = &r1 {
                    curves_ours += 1;
                    assert!(t.keeps_room(g, c), "{name}: a curve without its clearance");
                }
                if let (Some(a), Some(b)) = (&r0, &r1)
                    && a.cost > 0.0
                {
                    ccost_r += b.cost / a.cost;
                    n_cc += 1;
                }
            }
            let n = n_po.max(1) as f64;
            println!(
                "| {name} | {} | {c:.2} | {:.4} | {:.4} | {curves_paper} / {curves_ours} | {closer} | {:.4} | {:.2} |",
                wps.len(),
                cost_r / n,
                len_r / n,
                ccost_r / n_cc.max(1) as f64,
                ms(t_ours) / ms(t_paper).max(1e-9)
            );
        }
    }
}
