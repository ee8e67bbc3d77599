//! `planner-service replan` and `planner-service replan-bench`: the paper's on-line phase
//! (Sec. 4) offline.
//!
//! `replan` plans the old path on the old map (post-optimized riskA*), puts the UAV at
//! `--position` (a cell that path flies through), applies the change (a whole new map, or a
//! delta file) and repairs with Borderland, D* Lite or a full riskA*. It prints one JSON
//! object. Exit codes: 0 when a path was produced, 2 when the outcome is `no_solution`, 1 on
//! bad input.
//!
//! **Delta file** (`--delta FILE`): JSON of [`common::MapDelta`]:
//! `{"epoch": 0, "base_version": 0, "version": 1, "patches": [{"x0": 10, "y0": 4,
//! "width": 2, "height": 1, "values": [0.9, 1.0]}]}` — each patch a rectangle of new
//! risk-costs, row-major from its top row (`x` = column, `y` = row from the top of the map).
//! The old map is taken to be version `--map-version` (default 0) of `--map-epoch` (default
//! 0); a delta from any other version is rejected (a gap is never merged silently).
//!
//! `replan-bench` runs a Monte Carlo campaign of changes that matter (risk blobs over the
//! current path, new no-fly rectangles across it, risk drops near it) at random positions
//! along random paths, and compares the methods against a full riskA* on the new map. Time is
//! measured here, with the clock; the core never reads it.

use std::io::{IsTerminal as _, Write as _};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail};
use common::delta::Patch;
use common::dstar_lite::DStarLite;
use common::path::{GridPath, Polyline, validate_grid_path};
use common::postopt::{LosCost, post_optimize};
use common::repair::{
    self, ChangeKind, CurrentPath, Outcome, RepairContext, RepairMethod, RepairOptions,
    path_is_clear, point_at_length, random_change,
};
use common::rng::SplitMix64;
use common::search::Everywhere;
use common::{
    Budget, Cell, DiffMap, MapDelta, PlanOptions, Point, RiskGrid, Searcher, VersionedMap,
};
use serde_json::{Value, json};

use crate::maps::{LoadOptions, load_map_file};

fn parse_xy(s: &str) -> Result<(u32, u32), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("expected X,Y (two cell indices), got {s:?}"))?;
    let x = a
        .trim()
        .parse::<u32>()
        .map_err(|e| format!("bad X {a:?} in {s:?}: {e}"))?;
    let y = b
        .trim()
        .parse::<u32>()
        .map_err(|e| format!("bad Y {b:?} in {s:?}: {e}"))?;
    Ok((x, y))
}

fn parse_k(s: &str) -> Result<f64, String> {
    let k: f64 = s.parse().map_err(|e| format!("bad k {s:?}: {e}"))?;
    if k.is_finite() && k >= 0.0 {
        Ok(k)
    } else {
        Err(format!("k must be a finite number >= 0, got {s}"))
    }
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (a, b) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("expected WxH, got {s:?}"))?;
    let w: u32 = a.parse().map_err(|e| format!("bad width {a:?}: {e}"))?;
    let h: u32 = b.parse().map_err(|e| format!("bad height {b:?}: {e}"))?;
    if w < 8 || h < 8 || (w as u64 * h as u64) > (1 << 28) {
        return Err(format!(
            "synthetic size must be at least 8x8 and at most 2^28 cells, got {s}"
        ));
    }
    Ok((w, h))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodArg {
    Borderland,
    Dstarlite,
    Riskastar,
}

impl From<MethodArg> for RepairMethod {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Borderland => RepairMethod::Borderland,
            MethodArg::Dstarlite => RepairMethod::DStarLite,
            MethodArg::Riskastar => RepairMethod::RiskAStar,
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct ReplanArgs {
    /// The old map (the one the current path was planned on): .map, .asc, .yaml or .rpm.
    #[arg(long, value_name = "FILE")]
    pub map: PathBuf,
    /// The new map, same size as the old one.
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with = "delta",
        required_unless_present = "delta"
    )]
    pub new_map: Option<PathBuf>,
    /// A delta file (JSON of a MapDelta, see the module docs) to apply to the old map.
    #[arg(long, value_name = "FILE")]
    pub delta: Option<PathBuf>,
    /// Version of the old map, for the delta's gap check.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub map_version: u64,
    /// Publisher epoch of the old map, for the delta's check.
    #[arg(long, value_name = "E", default_value_t = 0)]
    pub map_epoch: u64,
    /// Start cell of the old path (`x` = column, `y` = row from the top).
    #[arg(long, value_name = "X,Y", value_parser = parse_xy)]
    pub start: (u32, u32),
    /// Goal cell.
    #[arg(long, value_name = "X,Y", value_parser = parse_xy)]
    pub goal: (u32, u32),
    /// The UAV's cell when the change arrives: a cell the old (post-optimized) path flies
    /// through.
    #[arg(long, value_name = "X,Y", value_parser = parse_xy)]
    pub position: (u32, u32),
    /// Repair method.
    #[arg(long, value_enum, default_value_t = MethodArg::Borderland)]
    pub algorithm: MethodArg,
    /// riskA*'s k (Eq. 5) for the old path and every search.
    #[arg(long, value_name = "K", default_value_t = 0.75, value_parser = parse_k)]
    pub k: f64,
    /// Cell size in metres for .map files (which have none).
    #[arg(long, value_name = "M")]
    pub cell_size_m: Option<f64>,
    /// Write the JSON here instead of stdout.
    #[arg(long, value_name = "FILE")]
    pub output: Option<PathBuf>,
}

fn load(path: &Path, cell_size_m: Option<f64>) -> anyhow::Result<RiskGrid> {
    let opts = LoadOptions {
        cell_size_m,
        ..LoadOptions::default()
    };
    load_map_file(path, &opts)
}

/// Reads a delta file (JSON of `MapDelta`); errors name the file, line and column.
pub fn read_delta(path: &Path) -> anyhow::Result<MapDelta> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read delta file {}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "{}: line {}, column {}: not a map delta ({e}); expected {{\"epoch\", \"base_version\", \"version\", \"patches\": [{{\"x0\", \"y0\", \"width\", \"height\", \"values\"}}]}}",
            path.display(),
            e.line(),
            e.column()
        )
    })
}

/// Where the UAV is on the polyline when it is in `cell`: the segment and a point of it
/// inside the cell (the middle of the stretch it spends there).
fn locate(grid: &RiskGrid, points: &[Point], cell: Cell) -> Option<(usize, Point)> {
    for (i, w) in points.windows(2).enumerate() {
        let len = w[0].dist(w[1]);
        let n = ((len / grid.cell_size_m()) * 64.0).ceil().max(1.0) as usize;
        let mut ts = Vec::new();
        for j in 0..=n {
            let t = j as f64 / n as f64;
            if grid.cell_at(w[0].lerp(w[1], t)) == Some(cell) {
                ts.push(t);
            }
        }
        if !ts.is_empty() {
            let t = ts[ts.len() / 2];
            return Some((i, w[0].lerp(w[1], t)));
        }
    }
    None
}

fn cells_json(cells: &[Cell]) -> Value {
    Value::Array(cells.iter().map(|c| json!([c.x, c.y])).collect())
}
fn points_json(points: &[Point]) -> Value {
    Value::Array(points.iter().map(|p| json!([p.x_m, p.y_m])).collect())
}

fn old_path(
    grid: &RiskGrid,
    start: Cell,
    goal: Cell,
    k: f64,
) -> anyhow::Result<(GridPath, Polyline)> {
    let gp = common::plan(
        grid,
        start,
        goal,
        &PlanOptions::riskastar(k),
        &Budget::unlimited(),
    )
    .with_context(|| format!("planning the old path from {start} to {goal} on the old map"))?;
    let pl = post_optimize(grid, &gp.waypoints(grid), LosCost::Exact);
    Ok((gp, pl))
}

pub fn run_replan(args: ReplanArgs) -> anyhow::Result<ExitCode> {
    let old = load(&args.map, args.cell_size_m)?;
    let cell = |(x, y): (u32, u32), what: &str| -> anyhow::Result<Cell> {
        if x >= old.width() || y >= old.height() {
            bail!(
                "--{what} {x},{y} is outside the {} x {} map {}",
                old.width(),
                old.height(),
                args.map.display()
            );
        }
        Ok(Cell::new(x, y))
    };
    let start = cell(args.start, "start")?;
    let goal = cell(args.goal, "goal")?;
    let position = cell(args.position, "position")?;
    let (gp, pl) = old_path(&old, start, goal, args.k)?;
    let old_cells = pl.cells(&old);
    let Some((seg, pos)) = locate(&old, &pl.points, position) else {
        let sample: Vec<String> = old_cells
            .iter()
            .take(12)
            .map(|c| format!("{},{}", c.x, c.y))
            .collect();
        bail!(
            "--position {},{} is not a cell of the old path from {start} to {goal} ({} cells; it starts {}{})",
            position.x,
            position.y,
            old_cells.len(),
            sample.join(" "),
            if old_cells.len() > 12 { " ..." } else { "" }
        );
    };
    // The change.
    let (new, diff) = match (&args.new_map, &args.delta) {
        (Some(p), _) => {
            let new = load(p, args.cell_size_m)?;
            let diff = DiffMap::between(&old, &new)
                .with_context(|| format!("{} against {}", p.display(), args.map.display()))?;
            (new, diff)
        }
        (None, Some(p)) => {
            let delta = read_delta(p)?;
            let mut vm = VersionedMap::new(old.clone(), args.map_epoch, args.map_version);
            let diff = vm.apply(&delta).with_context(|| {
                format!("applying delta {} to {}", p.display(), args.map.display())
            })?;
            (vm.grid, diff)
        }
        (None, None) => bail!("give --new-map FILE or --delta FILE"),
    };
    let current = CurrentPath::new(pl.points.clone()).from_position(seg, pos);
    let method: RepairMethod = args.algorithm.into();
    let opts = RepairOptions {
        plan: PlanOptions::riskastar(args.k),
        ..RepairOptions::default()
    };
    let mut ctx = RepairContext::new();
    if method == RepairMethod::DStarLite {
        // The search the UAV has kept since take-off, on the old map.
        let mut d = DStarLite::new(&old, start, goal)?;
        d.compute_shortest_path(&Budget::unlimited())?;
        ctx.dstar = Some(d);
    }
    let t0 = Instant::now();
    let r = repair::repair(
        method,
        &mut ctx,
        &new,
        &diff,
        &current,
        goal,
        &opts,
        &Budget::unlimited(),
    )
    .context("repairing the path")?;
    let solve_ms = t0.elapsed().as_secs_f64() * 1e3;
    let rep = &r.report;
    let (cells, waypoints, cost, length_m) = match &r.path {
        Some(p) => (
            p.cells(&new),
            p.points.clone(),
            Some(p.cost),
            Some(p.length_m),
        ),
        None => (Vec::new(), Vec::new(), None, None),
    };
    let out = json!({
        "algorithm": method.to_string(),
        "outcome": rep.outcome,
        "cells": cells_json(&cells),
        "waypoints": points_json(&waypoints),
        "cost": cost,
        "length_m": length_m,
        "avg_risk": match (cost, length_m) { (Some(c), Some(l)) if l > 0.0 => Some(c / l), _ => None },
        "old_cost_on_new_map": rep.old_cost_on_new_map,
        "old_path_valid": rep.old_path_valid,
        "solve_ms": solve_ms,
        "segments_found": rep.segments_found,
        "repaired": rep.repaired,
        "discarded": rep.discarded,
        "expanded": rep.expanded,
        "cells_visited": rep.cells_visited,
        "stretches": rep.stretches,
        "changed_cells_increased": diff.increased_count(),
        "changed_cells_decreased": diff.decreased_count(),
        "memory_bytes": ctx.memory_bytes(),
        "position": {"cell": [position.x, position.y], "point": [pos.x_m, pos.y_m]},
        "old_path": {
            "grid_cells": gp.cells.len(),
            "cost_on_old_map": pl.cost,
            "length_m": pl.length_m,
            "waypoints": points_json(&pl.points),
        },
    });
    let text = serde_json::to_string_pretty(&out)?;
    match &args.output {
        Some(p) => std::fs::write(p, text + "\n")
            .with_context(|| format!("cannot write {}", p.display()))?,
        None => println!("{text}"),
    }
    Ok(if rep.outcome == Outcome::NoSolution {
        ExitCode::from(2)
    } else {
        ExitCode::SUCCESS
    })
}

// ---------------------------------------------------------------------------------------
// replan-bench

#[derive(Debug, clap::Args)]
pub struct ReplanBenchArgs {
    /// Map file (.map, .asc, .yaml, .rpm).
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with = "synthetic",
        required_unless_present = "synthetic"
    )]
    pub map: Option<PathBuf>,
    /// Generate a seeded synthetic urban risk grid of W x H cells instead of reading a file.
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    pub synthetic: Option<(u32, u32)>,
    /// Number of changes (samples) in the campaign.
    #[arg(long, value_name = "N", default_value_t = 100)]
    pub changes: usize,
    /// Seed of every random choice (map, paths, positions, changes).
    #[arg(long, value_name = "S", default_value_t = 0)]
    pub seed: u64,
    /// One JSON object on stdout instead of tables.
    #[arg(long)]
    pub json: bool,
    /// riskA*'s k for every search.
    #[arg(long, value_name = "K", default_value_t = 0.75, value_parser = parse_k)]
    pub k: f64,
    /// Cell size of the synthetic map, and of .map files.
    #[arg(long, value_name = "M", default_value_t = 5.0)]
    pub cell_size_m: f64,
    /// Size of changes in cells (default: the map's shorter side / 25, within 3..=60).
    #[arg(long, value_name = "CELLS")]
    pub radius: Option<u32>,
    /// Borderland's local-window margin as a fraction of the area's extent (0 = Alg. 3 only,
    /// without the local-window refinement).
    #[arg(long, value_name = "F", default_value_t = 0.25)]
    pub refine_margin: f64,
    /// Print one line per sample on stderr (kind, outcome, branches, ratios, times).
    #[arg(long)]
    pub per_sample: bool,
    /// Time every method this many times per sample and keep its fastest run (each run
    /// repeats the same work from the same state and must give the same costs, grid and
    /// post-optimized; the minimum filters out the moments the scheduler gave the core to
    /// something else). The grid time reported is that of the fastest full run. D* Lite's
    /// runs but the last repair copies of its search made outside the clock, the last one
    /// the search itself.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=20))]
    pub reps: u32,
    /// Change kinds to draw from (comma separated): risk_blob, no_fly_rect, risk_drop.
    #[arg(
        long,
        value_name = "LIST",
        default_value = "risk_blob,no_fly_rect,risk_drop"
    )]
    pub kinds: String,
}

/// A seeded synthetic city: smooth population-like risk (two octaves of value noise) over a
/// street grid, with no-fly buildings inside some blocks. Values in [0.02, 0.7], ~10 % no-fly.
pub fn synthetic_grid(w: u32, h: u32, cell_size_m: f64, seed: u64) -> anyhow::Result<RiskGrid> {
    let mut rng = SplitMix64::new(seed ^ 0x5EED_C17F);
    let noise = |rng: &mut SplitMix64, spacing: u32| -> Vec<f32> {
        let lw = w / spacing + 2;
        let lh = h / spacing + 2;
        let lat: Vec<f64> = (0..lw * lh).map(|_| rng.next_f64()).collect();
        let mut out = Vec::with_capacity((w * h) as usize);
        for y in 0..h {
            let fy = y as f64 / spacing as f64;
            let (y0, ty) = (fy.floor() as u32, fy.fract());
            for x in 0..w {
                let fx = x as f64 / spacing as f64;
                let (x0, tx) = (fx.floor() as u32, fx.fract());
                let at = |xx: u32, yy: u32| lat[(yy * lw + xx) as usize];
                let a = at(x0, y0) * (1.0 - tx) + at(x0 + 1, y0) * tx;
                let b = at(x0, y0 + 1) * (1.0 - tx) + at(x0 + 1, y0 + 1) * tx;
                out.push((a * (1.0 - ty) + b * ty) as f32);
            }
        }
        out
    };
    let coarse = noise(&mut rng, (w.min(h) / 6).clamp(8, 256));
    let fine = noise(&mut rng, 6);
    let mut v: Vec<f32> = coarse
        .iter()
        .zip(&fine)
        .map(|(&c, &f)| 0.02 + 0.5 * c * c + 0.18 * f)
        .collect();
    // Blocks of 10-18 cells between one-cell streets; a building in about a third of them.
    let mut by = 1u32;
    while by < h {
        let bh = 10 + rng.below(9) as u32;
        let mut bx = 1u32;
        while bx < w {
            let bw = 10 + rng.below(9) as u32;
            if rng.next_f64() < 0.35 {
                let ix = bx + 1 + rng.below(3) as u32;
                let iy = by + 1 + rng.below(3) as u32;
                let ex = (bx + bw - 2 - rng.below(3) as u32).min(w - 1);
                let ey = (by + bh - 2 - rng.below(3) as u32).min(h - 1);
                for y in iy..=ey {
                    for x in ix..=ex {
                        v[(y * w + x) as usize] = 1.0;
                    }
                }
            }
            bx += bw + 1;
        }
        by += bh + 1;
    }
    Ok(RiskGrid::new(w, h, cell_size_m, 0.01, v)?)
}

/// One timed run of a method: its result, the time of its grid part and its total time
/// (ms), and the costs (grid, post-optimized) a repeated run must reproduce.
struct Run<R> {
    out: R,
    grid_ms: f64,
    total_ms: f64,
    costs: [Option<f64>; 2],
}

/// Runs a method `reps` times (`run` gets the run's number) and returns the last result with
/// the grid and total times of the fastest run; fails if a run's costs differ from the first's.
fn fastest_of<R>(
    reps: u32,
    what: &str,
    mut run: impl FnMut(u32) -> anyhow::Result<Run<R>>,
) -> anyhow::Result<(R, f64, f64)> {
    let mut first: Option<[Option<f64>; 2]> = None;
    let mut best = (f64::INFINITY, f64::INFINITY);
    let mut last = None;
    for rep in 0..reps.max(1) {
        let r = run(rep)?;
        match first {
            Some(c) if c != r.costs => {
                bail!(
                    "{what}: a repeated run gave costs {:?} after {c:?}",
                    r.costs
                )
            }
            Some(_) => {}
            None => first = Some(r.costs),
        }
        if r.total_ms < best.1 {
            best = (r.grid_ms, r.total_ms);
        }
        last = Some(r.out);
    }
    Ok((last.expect("at least one run"), best.0, best.1))
}

/// A grid search's result, timed from `t` (when the search began), post-optimized as the
/// planner does ([`repair::finish_grid_path`]) and timed again: the [`Run`] of riskA*'s
/// reference and of D* Lite.
fn post_optimized_run<E>(
    t: Instant,
    grid_path: Result<GridPath, E>,
    new: &RiskGrid,
    pos: Point,
    opts: &RepairOptions,
) -> Run<(Result<GridPath, E>, Option<Polyline>)> {
    let grid_ms = t.elapsed().as_secs_f64() * 1e3;
    let po = grid_path
        .as_ref()
        .ok()
        .map(|gp| repair::finish_grid_path(new, pos, gp, opts));
    let total_ms = t.elapsed().as_secs_f64() * 1e3;
    Run {
        costs: [
            grid_path.as_ref().ok().map(|p| p.cost),
            po.as_ref().map(|p| p.cost),
        ],
        out: (grid_path, po),
        grid_ms,
        total_ms,
    }
}

#[derive(Debug, Default, Clone)]
struct Series {
    time_ms: Vec<f64>,
    time_ratio: Vec<f64>,
    cost_ratio: Vec<f64>,
    valid: usize,
    total: usize,
    outcomes: std::collections::BTreeMap<String, usize>,
}

impl Series {
    fn push(&mut self, ms: f64, full_ms: f64, ratio: Option<f64>, valid: bool, outcome: &str) {
        self.time_ms.push(ms);
        self.time_ratio.push(ms / full_ms.max(1e-9));
        if let Some(r) = ratio {
            self.cost_ratio.push(r);
        }
        self.total += 1;
        self.valid += valid as usize;
        *self.outcomes.entry(outcome.to_string()).or_default() += 1;
    }
    fn json(&self) -> Value {
        json!({
            "samples": self.total,
            "time_ms": {"median": quantile(&self.time_ms, 0.5), "p95": quantile(&self.time_ms, 0.95)},
            "time_vs_full": {"median": quantile(&self.time_ratio, 0.5), "p95": quantile(&self.time_ratio, 0.95)},
            "cost_ratio": {"median": quantile(&self.cost_ratio, 0.5), "p95": quantile(&self.cost_ratio, 0.95), "max": quantile(&self.cost_ratio, 1.0)},
            "valid_rate": if self.total > 0 { self.valid as f64 / self.total as f64 } else { 0.0 },
            "outcomes": self.outcomes,
        })
    }
}

/// Nearest-rank quantile; NaN for no data.
fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let i = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1;
    s[i]
}

fn parse_kinds(s: &str) -> anyhow::Result<Vec<ChangeKind>> {
    let mut out = Vec::new();
    for k in s.split(',').map(str::trim).filter(|k| !k.is_empty()) {
        out.push(match k {
            "risk_blob" | "blob" => ChangeKind::RiskBlob,
            "no_fly_rect" | "nofly" | "no_fly" => ChangeKind::NoFlyRect,
            "risk_drop" | "drop" => ChangeKind::RiskDrop,
            other => bail!("--kinds: unknown change kind {other:?}: expected risk_blob, no_fly_rect or risk_drop"),
        });
    }
    if out.is_empty() {
        bail!("--kinds: give at least one change kind");
    }
    Ok(out)
}

struct Progress {
    on: bool,
    total: usize,
}
impl Progress {
    fn show(&self, done: usize, label: &str) {
        if self.on {
            let width = 30;
            let filled = done * width / self.total.max(1);
            eprint!(
                "\r[{}{}] {done}/{} {label:<24}",
                "#".repeat(filled),
                " ".repeat(width - filled),
                self.total
            );
            let _ = std::io::stderr().flush();
        }
    }
    fn done(&self) {
        if self.on {
            eprintln!();
        }
    }
}

pub fn run_bench(args: ReplanBenchArgs) -> anyhow::Result<ExitCode> {
    let kinds = parse_kinds(&args.kinds)?;
    if args.changes == 0 {
        bail!("--changes must be at least 1");
    }
    let (base, map_name) = match (&args.map, args.synthetic) {
        (Some(p), _) => (load(p, Some(args.cell_size_m))?, p.display().to_string()),
        (None, Some((w, h))) => (
            synthetic_grid(w, h, args.cell_size_m, args.seed)?,
            format!("synthetic {w}x{h} (seed {})", args.seed),
        ),
        (None, None) => bail!("give --map FILE or --synthetic WxH"),
    };
    let (w, h) = (base.width(), base.height());
    let radius = args.radius.unwrap_or((w.min(h) / 25).clamp(3, 60));
    let mut opts = RepairOptions {
        plan: PlanOptions::riskastar(args.k),
        ..RepairOptions::default()
    };
    if !(args.refine_margin.is_finite() && args.refine_margin >= 0.0) {
        bail!(
            "--refine-margin must be a number >= 0, got {}",
            args.refine_margin
        );
    }
    opts.borderland.refine = args.refine_margin > 0.0;
    opts.borderland.refine_margin = args.refine_margin;
    let mut rng = SplitMix64::new(args.seed);
    let mut reference = Searcher::new();
    let mut ctx = RepairContext::new();
    let mut bl = Series::default();
    let mut ds = Series::default();
    let mut ds_grid = Series::default();
    let mut full = Series::default();
    let mut by_kind: std::collections::BTreeMap<String, Series> = Default::default();
    let mut no_solution = 0usize;
    let mut dstar_bytes = 0usize;
    let progress = Progress {
        on: std::io::stderr().is_terminal(),
        total: args.changes,
    };
    let min_dist = 0.4 * ((w as f64).hypot(h as f64));
    let mut done = 0usize;
    let mut attempts = 0usize;
    while done < args.changes {
        attempts += 1;
        if attempts > args.changes * 50 + 100 {
            bail!(
                "could not draw {} usable samples on {map_name} (found {done})",
                args.changes
            );
        }
        progress.show(done, "planning");
        let cell = |rng: &mut SplitMix64| loop {
            let c = Cell::new(rng.below(w as u64) as u32, rng.below(h as u64) as u32);
            if !base.is_no_fly(c) {
                break c;
            }
        };
        let start = cell(&mut rng);
        let goal = cell(&mut rng);
        let d = (start.x as f64 - goal.x as f64).hypot(start.y as f64 - goal.y as f64);
        if d < min_dist {
            continue;
        }
        let Ok((_, old_pl)) = old_path(&base, start, goal, args.k) else {
            continue;
        };
        // Fly part of the way.
        let len = old_pl.length_m;
        let (seg, pos) = point_at_length(&old_pl.points, len * rng.range_f64(0.05, 0.6));
        let current = CurrentPath::new(old_pl.points.clone()).from_position(seg, pos);
        let Some(pos_cell) = base.cell_at(pos) else {
            continue;
        };
        let rem: f64 = current.points.windows(2).map(|w| w[0].dist(w[1])).sum();
        let (_, at_pt) = point_at_length(&current.points, rem * rng.range_f64(0.05, 0.9));
        let Some(at) = base.cell_at(at_pt) else {
            continue;
        };
        let kind = kinds[rng.below(kinds.len() as u64) as usize];
        let r = radius / 2 + rng.below(radius as u64) as u32;
        let patch: Patch = random_change(&base, at, kind, r.max(1), &mut rng, &[pos_cell, goal]);
        let (x0, y0, x1, y1) = (
            patch.x0,
            patch.y0,
            patch.x0 + patch.width - 1,
            patch.y0 + patch.height - 1,
        );
        let mut vm = VersionedMap::new(base.clone(), 0, 0);
        let delta = MapDelta {
            epoch: 0,
            base_version: 0,
            version: 1,
            patches: vec![patch],
        };
        let diff = vm.apply(&delta)?;
        let new = &vm.grid;
        if diff.increased_count() + diff.decreased_count() == 0 {
            continue;
        }
        // D* Lite kept since take-off (not timed: built before the change).
        let mut dstar = DStarLite::new(&base, start, goal)?;
        dstar.compute_shortest_path(&Budget::unlimited())?;

        // Reference: full riskA* from the position on the new map, then post-optimization.
        progress.show(done, "riskA* (reference)");
        let ((ref_grid, ref_po), t_search, t_full) = fastest_of(args.reps, "riskA*", |_| {
            let t = Instant::now();
            let grid_path = reference.search(
                new,
                pos_cell,
                goal,
                &opts.plan,
                &Everywhere,
                &Budget::unlimited(),
            );
            Ok(post_optimized_run(t, grid_path, new, pos, &opts))
        })?;
        let ref_cost = ref_po.as_ref().map(|p| p.cost);
        let ref_grid_cost = ref_grid.as_ref().ok().map(|p| p.cost);
        if ref_po.is_none() {
            no_solution += 1;
        }
        let reaches = |p: &Polyline| {
            path_is_clear(new, &p.points)
                && p.points.first() == Some(&pos)
                && p.points.last().and_then(|&q| new.cell_at(q)) == Some(goal)
        };
        full.push(
            t_full,
            t_full,
            ref_cost.map(|_| 1.0),
            ref_po.as_ref().is_none_or(reaches),
            if ref_po.is_some() {
                "repaired"
            } else {
                "no_solution"
            },
        );

        // Borderland.
        progress.show(done, "borderland");
        let (b, _, t_b) = fastest_of(args.reps, "Borderland", |_| {
            let t = Instant::now();
            let b = repair::repair(
                RepairMethod::Borderland,
                &mut ctx,
                new,
                &diff,
                &current,
                goal,
                &opts,
                &Budget::unlimited(),
            )?;
            let ms = t.elapsed().as_secs_f64() * 1e3;
            Ok(Run {
                costs: [None, b.path.as_ref().map(|p| p.cost)],
                out: b,
                grid_ms: ms,
                total_ms: ms,
            })
        })?;
        let b_ratio = match (&b.path, ref_cost) {
            (Some(p), Some(c)) => Some(p.cost / c),
            _ => None,
        };
        let b_valid = match &b.path {
            Some(p) => reaches(p),
            None => ref_cost.is_none(),
        };
        bl.push(t_b, t_full, b_ratio, b_valid, &b.report.outcome.to_string());
        if args.per_sample {
            let branches: Vec<String> = b
                .report
                .stretches
                .iter()
                .map(|s| {
                    format!(
                        "{:?}/{}/{}",
                        s.branch,
                        s.area_cells,
                        if s.replaced { "R" } else { "k" }
                    )
                })
                .collect();
            eprintln!(
                "sample {done}: {kind} r={r} {} ratio {:.4} t_b {:.2} t_full {:.2} exp {} ref_exp {} old/ref {:.4} {}",
                b.report.outcome,
                b_ratio.unwrap_or(f64::NAN),
                t_b,
                t_full,
                b.report.expanded,
                ref_grid.as_ref().map_or(0, |g| g.expanded),
                b.report.old_cost_on_new_map / ref_cost.unwrap_or(f64::NAN),
                branches.join(" ")
            );
        }
        by_kind.entry(kind.to_string()).or_default().push(
            t_b,
            t_full,
            b_ratio,
            b_valid,
            &b.report.outcome.to_string(),
        );

        // D* Lite: move the start, feed the changed rectangle, repair; then post-optimize.
        progress.show(done, "d* lite");
        let mut kept = Some(dstar);
        let ((dp, d_po), t_d_grid, t_d) = fastest_of(args.reps, "D* Lite", |rep| {
            // Every run repairs the same search as it was before the change (a copy, not
            // timed, for all runs but the last).
            let mut dstar = if rep + 1 == args.reps {
                kept.take().expect("the last run takes the search")
            } else {
                kept.clone().expect("the search is kept until the last run")
            };
            let t = Instant::now();
            dstar.move_start(pos_cell)?;
            dstar.update_rect(new, x0, y0, x1, y1)?;
            dstar.compute_shortest_path(&Budget::unlimited())?;
            let run = post_optimized_run(t, dstar.path(), new, pos, &opts);
            dstar_bytes = dstar_bytes.max(dstar.memory_bytes());
            Ok(run)
        })?;
        let d_valid = match (&dp, &d_po) {
            (Ok(gp), Some(p)) => validate_grid_path(new, &gp.cells).is_ok() && reaches(p),
            _ => ref_cost.is_none(),
        };
        let d_ratio = match (&d_po, ref_cost) {
            (Some(p), Some(c)) => Some(p.cost / c),
            _ => None,
        };
        let dg_ratio = match (&dp, ref_grid_cost) {
            (Ok(p), Some(c)) => Some(p.cost / c),
            _ => None,
        };
        let d_out = if dp.is_ok() {
            "repaired"
        } else {
            "no_solution"
        };
        if args.per_sample {
            eprintln!(
                "sample {done}: dstarlite {d_out} t_d {t_d:.3} t_d_grid {t_d_grid:.3} t_search {t_search:.3} t_full {t_full:.3}"
            );
        }
        ds.push(t_d, t_full, d_ratio, d_valid, d_out);
        ds_grid.push(t_d_grid, t_search, dg_ratio, d_valid, d_out);
        done += 1;
    }
    progress.show(done, "done");
    progress.done();
    let report = json!({
        "map": map_name,
        "width": w,
        "height": h,
        "cell_size_m": base.cell_size_m(),
        "changes": args.changes,
        "seed": args.seed,
        "k": args.k,
        "change_radius_cells": radius,
        "refine_margin": args.refine_margin,
        "reps": args.reps,
        "kinds": kinds.iter().map(|k| k.to_string()).collect::<Vec<_>>(),
        "reference_no_solution": no_solution,
        "methods": {
            "borderland": bl.json(),
            "dstarlite": ds.json(),
            "dstarlite_grid": ds_grid.json(),
            "riskastar": full.json(),
        },
        "borderland_by_kind": by_kind.iter().map(|(k, s)| (k.clone(), s.json())).collect::<serde_json::Map<_, _>>(),
        "dstar_memory_bytes": dstar_bytes,
        "dstar_bytes_per_cell": common::dstar_lite::BYTES_PER_CELL,
    });
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_tables(&report);
    }
    Ok(ExitCode::SUCCESS)
}

fn print_tables(r: &Value) {
    let f = |v: &Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.3}"));
    println!(
        "{}: {} changes, seed {}, change radius {} cells",
        r["map"].as_str().unwrap_or(""),
        r["changes"],
        r["seed"],
        r["change_radius_cells"]
    );
    println!(
        "{:<26} {:>10} {:>10} {:>9} {:>9} {:>8} {:>8} {:>8} {:>7}",
        "method", "t med ms", "t p95 ms", "t/full", "t/f p95", "c med", "c p95", "c max", "valid"
    );
    let rows = [
        ("riskastar", "full riskA* + PO"),
        ("borderland", "Borderland"),
        ("dstarlite", "D* Lite + PO"),
        ("dstarlite_grid", "D* Lite (grid, vs search)"),
    ];
    for (key, name) in rows {
        let m = &r["methods"][key];
        println!(
            "{:<26} {:>10} {:>10} {:>9} {:>9} {:>8} {:>8} {:>8} {:>6.1}%",
            name,
            f(&m["time_ms"]["median"]),
            f(&m["time_ms"]["p95"]),
            f(&m["time_vs_full"]["median"]),
            f(&m["time_vs_full"]["p95"]),
            f(&m["cost_ratio"]["median"]),
            f(&m["cost_ratio"]["p95"]),
            f(&m["cost_ratio"]["max"]),
            m["valid_rate"].as_f64().unwrap_or(0.0) * 100.0
        );
    }
    println!(
        "Borderland outcomes: {}",
        r["methods"]["borderland"]["outcomes"]
    );
    if let Some(m) = r["borderland_by_kind"].as_object() {
        for (k, s) in m {
            println!(
                "  {k:<12} n={:<4} cost ratio med {} p95 {} max {}  t/full med {}",
                s["samples"],
                f(&s["cost_ratio"]["median"]),
                f(&s["cost_ratio"]["p95"]),
                f(&s["cost_ratio"]["max"]),
                f(&s["time_vs_full"]["median"])
            );
        }
    }
    println!(
        "D* Lite memory: {} bytes ({} B/cell)",
        r["dstar_memory_bytes"], r["dstar_bytes_per_cell"]
    );
}
