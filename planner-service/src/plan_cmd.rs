//! `planner-service plan`: plan one path, or a batch of queries, on a map file, offline.
//!
//! The command is a thin shell: it reads the map ([`crate::maps`]), runs the pure planner of
//! `common` (riskA*, A* or RA*, then optionally post-optimization and Dubins smoothing),
//! measures the solve time with the clock (the core never reads it) and writes one of four
//! formats: JSON (default), GeoJSON, QGroundControl `.plan` or SVG.
//!
//! Exit codes: 0 on success; 1 on a bad argument, an unreadable map or a failed query; 2 when
//! a batch (`--queries`) ran to the end but at least one of its queries failed.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::ValueEnum;
use common::export::{geojson, qgc, svg};
use common::geo::GeoRef;
use common::landmarks::Landmarks;
use common::path::{GridPath, Polyline};
use common::postopt::{self, LosCost};
use common::search::Everywhere;
use common::smooth::{self, SmoothOptions, SmoothTuning, Trajectory};
use common::{Algorithm, Budget, Cell, Point, RiskGrid, Searcher};
use serde_json::{Map, Value, json};

use crate::maps::{LoadOptions, load_map};

/// Output formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum OutputFormat {
    /// One JSON object with the path and its metrics (one line per query in a batch).
    Json,
    /// A GeoJSON Feature with the final path as a WGS84 LineString (geo-referenced maps).
    Geojson,
    /// A QGroundControl mission plan (geo-referenced maps).
    QgcPlan,
    /// An SVG of the risk-map with the grid path, post-optimized path and smoothed curve.
    Svg,
}

/// How line-of-sight shortcuts are costed by the post-optimization.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LosCostArg {
    /// The exact risk integral along the segment.
    Exact,
    /// The paper's trapezoidal rule over points interpolated at the cell size.
    Sampled,
}

#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// Map file: .map (Moving AI), .asc (ESRI ASCII grid), .yaml (Nav2) or .rpm (riskplan).
    #[arg(long, value_name = "FILE")]
    pub map: PathBuf,
    /// Start cell, `x` = column, `y` = row from the top of the map.
    #[arg(long, value_name = "X,Y", value_parser = parse_xy, allow_hyphen_values = true,
          required_unless_present = "queries", conflicts_with = "queries", requires = "goal")]
    pub start: Option<(i64, i64)>,
    /// Goal cell, `x` = column, `y` = row from the top of the map.
    #[arg(long, value_name = "X,Y", value_parser = parse_xy, allow_hyphen_values = true,
          required_unless_present = "queries", conflicts_with = "queries", requires = "start")]
    pub goal: Option<(i64, i64)>,
    /// Batch of queries, one `sx,sy,gx,gy` per line (`#` starts a comment); prints one JSON
    /// line per query, in order.
    #[arg(long, value_name = "FILE.csv")]
    pub queries: Option<PathBuf>,
    /// Planner: riskastar (paper Alg. 1), astar (length only) or rastar (Guglieri et al.).
    #[arg(long, default_value = "riskastar")]
    pub algorithm: Algorithm,
    /// Heuristic weight k of Eq. 5 (>= 0; <= 1 keeps riskA* optimal). Default 0.75 for
    /// riskastar (the paper's), 1 for astar and rastar.
    #[arg(long, value_name = "F", value_parser = parse_k, allow_negative_numbers = true)]
    pub k: Option<f64>,
    /// RA* risk weight w: a move onto cell b costs dist + w * r(b) * cell size (default 1;
    /// rastar only).
    #[arg(long, value_name = "W", value_parser = parse_non_negative,
          allow_negative_numbers = true)]
    pub ra_weight: Option<f64>,
    /// Post-optimize the grid path by line-of-sight shortcuts (paper Alg. 2).
    #[arg(long)]
    pub post_opt: bool,
    /// Cost model of the shortcuts (default exact; with --post-opt).
    #[arg(long, value_enum)]
    pub los_cost: Option<LosCostArg>,
    /// Smooth the final path with Dubins curves (needs --turn-radius-m).
    #[arg(long, requires = "turn_radius_m")]
    pub smooth: bool,
    /// Turn radius of the smoothing, metres.
    #[arg(long, value_name = "R", value_parser = parse_positive, allow_negative_numbers = true)]
    pub turn_radius_m: Option<f64>,
    /// Smallest radius the smoothing may fall back to near no-fly cells (default R / 4).
    #[arg(long, value_name = "R", value_parser = parse_positive, allow_negative_numbers = true)]
    pub min_turn_radius_m: Option<f64>,
    /// Room every post-optimized shortcut and every Dubins leg keeps from no-fly cells,
    /// metres, for a vehicle's tracking error. Default: the flight clearance the service
    /// gives the paths its UAVs fly (1 m, at most a quarter cell; for smoothing also at most
    /// half of --min-turn-radius-m). 0 is the paper's Alg. 2 and Sec. 5, which only forbid
    /// touching no-fly cells.
    #[arg(long, value_name = "M", value_parser = parse_non_negative,
          allow_negative_numbers = true)]
    pub clearance_m: Option<f64>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = OutputFormat::Json)]
    pub format: OutputFormat,
    /// Write the output to this file instead of standard output.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Risk-cost of flyable cells of maps without risk values (Moving AI .map, trinary Nav2;
    /// default 0.5).
    #[arg(long, value_name = "R", value_parser = parse_open_unit,
          allow_negative_numbers = true)]
    pub uniform_risk: Option<f64>,
    /// Cell size of Moving AI .map files, metres (default 1).
    #[arg(long, value_name = "M", value_parser = parse_positive, allow_negative_numbers = true)]
    pub cell_size_m: Option<f64>,
    /// Floor of flyable risk-costs (default: the file's for .rpm, else 0.01).
    #[arg(long, value_name = "R", value_parser = parse_open_unit, allow_negative_numbers = true)]
    pub r_min: Option<f64>,
    /// Stop a search after this many expanded cells.
    #[arg(long, value_name = "N")]
    pub max_expansions: Option<u64>,
    /// Guide riskA* with the motion costs from N landmark cells besides Eq. 11 (an addition
    /// to the paper: the same optimal cost for k <= 1, fewer expansions). Building them costs
    /// N + 1 full Dijkstra searches, once per run, so it pays off for --queries batches.
    #[arg(long, value_name = "N", value_parser = parse_landmarks)]
    pub landmarks: Option<usize>,
    /// Geo-reference the map's south-west corner at this WGS84 position (overrides the
    /// file's), for the GeoJSON and QGroundControl exports.
    #[arg(long, value_name = "LAT,LON", value_parser = parse_lat_lon, allow_hyphen_values = true)]
    pub geo_origin: Option<(f64, f64)>,
    /// Flight altitude above home of the QGroundControl mission, metres.
    #[arg(long, value_name = "M", default_value_t = 50.0, value_parser = parse_positive,
          allow_negative_numbers = true)]
    pub altitude_m: f64,
    /// Longer side of the SVG picture, pixels (16 to 16384).
    #[arg(long, value_name = "PX", default_value_t = 1024, value_parser = parse_svg_px)]
    pub svg_px: u32,
}

fn parse_svg_px(s: &str) -> Result<u32, String> {
    match s.trim().parse::<u32>() {
        Ok(n) if (16..=16384).contains(&n) => Ok(n),
        _ => Err(format!(
            "expected a picture size from 16 to 16384 pixels, got {s:?}"
        )),
    }
}

fn parse_landmarks(s: &str) -> Result<usize, String> {
    let max = common::landmarks::MAX_LANDMARKS;
    match s.trim().parse::<usize>() {
        Ok(n) if (1..=max).contains(&n) => Ok(n),
        _ => Err(format!(
            "expected a landmark count from 1 to {max}, got {s:?}"
        )),
    }
}

fn parse_xy(s: &str) -> Result<(i64, i64), String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        return Err(format!("expected a cell as X,Y (column,row), got {s:?}"));
    }
    let n = |t: &str, what: &str| {
        t.parse::<i64>()
            .map_err(|_| format!("{what} {t:?} in {s:?} is not a whole number"))
    };
    Ok((n(parts[0], "x")?, n(parts[1], "y")?))
}

fn parse_lat_lon(s: &str) -> Result<(f64, f64), String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let v: Vec<f64> = parts.iter().filter_map(|p| p.parse().ok()).collect();
    match v[..] {
        [lat, lon] if parts.len() == 2 && lat.abs() <= 90.0 && lon.abs() <= 180.0 => Ok((lat, lon)),
        _ => Err(format!(
            "expected LAT,LON in degrees (latitude in [-90, 90], longitude in [-180, 180]), got {s:?}"
        )),
    }
}

fn parse_f64(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("{s:?} is not a finite number")),
    }
}

fn parse_k(s: &str) -> Result<f64, String> {
    let v = parse_f64(s)?;
    if v < 0.0 {
        return Err(format!(
            "k must be >= 0 (0 = Dijkstra, <= 1 optimal), got {v}"
        ));
    }
    Ok(v)
}

fn parse_non_negative(s: &str) -> Result<f64, String> {
    let v = parse_f64(s)?;
    if v < 0.0 {
        return Err(format!("must be >= 0, got {v}"));
    }
    Ok(v)
}

fn parse_positive(s: &str) -> Result<f64, String> {
    let v = parse_f64(s)?;
    if v <= 0.0 {
        return Err(format!("must be > 0, got {v}"));
    }
    Ok(v)
}

fn parse_open_unit(s: &str) -> Result<f64, String> {
    let v = parse_f64(s)?;
    if !(v > 0.0 && v < 1.0) {
        return Err(format!("must be in (0, 1), got {v}"));
    }
    Ok(v)
}

/// Everything a query needs besides its endpoints.
struct Config {
    opts: common::PlanOptions,
    /// Landmark bounds guiding riskA*, with the time their building took.
    landmarks: Option<(Landmarks, f64)>,
    max_expansions: Option<u64>,
    post_opt: Option<LosCost>,
    smooth: Option<SmoothOptions>,
    /// Room from no-fly cells of post-optimization's shortcuts (metres).
    clearance_m: f64,
    /// The smoother's knobs (its clearance included).
    tuning: SmoothTuning,
}

/// One planned query.
struct Planned {
    start: Cell,
    goal: Cell,
    path: GridPath,
    post: Option<Polyline>,
    trajectory: Option<Trajectory>,
    solve_ms: f64,
    post_opt_ms: f64,
    smooth_ms: f64,
}

impl Planned {
    /// The final polyline: post-optimized when asked, else the grid path's cell centres.
    fn final_points(&self, grid: &RiskGrid) -> Vec<Point> {
        match &self.post {
            Some(p) => p.points.clone(),
            None => self.path.waypoints(grid),
        }
    }

    /// (length, cost, average risk) of the final path.
    fn final_metrics(&self) -> (f64, f64, f64) {
        match &self.post {
            Some(p) => (p.length_m, p.cost, p.avg_risk()),
            None => (self.path.length_m, self.path.cost, self.path.avg_risk()),
        }
    }

    fn to_json(&self, grid: &RiskGrid, cfg: &Config) -> Value {
        let (length_m, cost, avg_risk) = self.final_metrics();
        let cells: Vec<[u32; 2]> = self.path.cells.iter().map(|c| [c.x, c.y]).collect();
        let waypoints: Vec<[f64; 2]> = self
            .final_points(grid)
            .iter()
            .map(|p| [p.x_m, p.y_m])
            .collect();
        let mut o = json!({
            "algorithm": cfg.opts.algorithm.to_string(),
            "k": cfg.opts.k,
            "start": [self.start.x, self.start.y],
            "goal": [self.goal.x, self.goal.y],
            "cells": cells,
            "waypoints": waypoints,
            "length_m": length_m,
            "cost": cost,
            "avg_risk": avg_risk,
            "grid_path": {
                "length_m": self.path.length_m,
                "cost": self.path.cost,
                "avg_risk": self.path.avg_risk(),
            },
            "post_optimized": self.post.is_some(),
            "clearance_m": cfg.clearance_m,
            "expanded": self.path.expanded,
            "solve_ms": self.solve_ms,
        });
        if cfg.opts.algorithm == Algorithm::RaStar {
            o["ra_weight"] = json!(cfg.opts.ra_weight);
        }
        if let Some((lm, build_ms)) = &cfg.landmarks {
            o["landmarks"] = json!(lm.count());
            o["landmarks_build_ms"] = json!(build_ms);
        }
        if self.post.is_some() {
            o["post_opt_ms"] = json!(self.post_opt_ms);
        }
        if let Some(t) = &self.trajectory {
            o["trajectory"] = serde_json::to_value(t).unwrap_or(Value::Null);
            o["smooth_ms"] = json!(self.smooth_ms);
        }
        o
    }
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

fn plan_one(
    grid: &RiskGrid,
    searcher: &mut Searcher,
    start: (i64, i64),
    goal: (i64, i64),
    cfg: &Config,
) -> anyhow::Result<Planned> {
    let start_c = grid
        .check_cell(start.0, start.1)
        .map_err(|e| anyhow::anyhow!("start {e}"))?;
    let goal_c = grid
        .check_cell(goal.0, goal.1)
        .map_err(|e| anyhow::anyhow!("goal {e}"))?;
    let budget = match cfg.max_expansions {
        Some(n) => Budget::expansions(n),
        None => Budget::unlimited(),
    };
    let t = Instant::now();
    let path = match &cfg.landmarks {
        Some((lm, _)) => {
            searcher.search_guided(grid, start_c, goal_c, &cfg.opts, &Everywhere, &budget, lm)?
        }
        None => searcher.search(grid, start_c, goal_c, &cfg.opts, &Everywhere, &budget)?,
    };
    let solve_ms = ms_since(t);

    let t = Instant::now();
    let post = cfg.post_opt.map(|mode| {
        postopt::post_optimize_with_clearance(grid, &path.waypoints(grid), mode, cfg.clearance_m)
    });
    let post_opt_ms = ms_since(t);

    let t = Instant::now();
    let trajectory = match &cfg.smooth {
        Some(so) => {
            // Smooth the final polyline; a grid path is first reduced to its corners.
            let pts = match &post {
                Some(p) => p.points.clone(),
                None => postopt::simplify_collinear(&path.waypoints(grid)),
            };
            Some(
                smooth::smooth_path_with(grid, &pts, so, &cfg.tuning)
                    .map_err(|e| anyhow::anyhow!("smoothing failed: {e}"))?,
            )
        }
        None => None,
    };
    let smooth_ms = ms_since(t);
    Ok(Planned {
        start: start_c,
        goal: goal_c,
        path,
        post,
        trajectory,
        solve_ms,
        post_opt_ms,
        smooth_ms,
    })
}

/// Points of the smoothed curve for drawing, sampled every quarter cell along it.
fn smoothed_points(t: &Trajectory, grid: &RiskGrid) -> Vec<Point> {
    t.sample(grid.cell_size_m() / 4.0)
        .iter()
        .map(|p| p.point())
        .collect()
}

fn render(grid: &RiskGrid, p: &Planned, cfg: &Config, args: &PlanArgs) -> anyhow::Result<String> {
    Ok(match args.format {
        OutputFormat::Json => serde_json::to_string(&p.to_json(grid, cfg))? + "\n",
        OutputFormat::Geojson => {
            let mut props = Map::new();
            let Value::Object(all) = p.to_json(grid, cfg) else {
                unreachable!("to_json builds an object")
            };
            for (k, v) in all {
                if !matches!(k.as_str(), "cells" | "waypoints" | "trajectory") {
                    props.insert(k, v);
                }
            }
            let f = geojson::linestring_feature(grid, &p.final_points(grid), props)?;
            serde_json::to_string_pretty(&f)? + "\n"
        }
        OutputFormat::QgcPlan => {
            let opts = qgc::QgcOptions {
                altitude_m: args.altitude_m,
                ..qgc::QgcOptions::default()
            };
            let plan = qgc::mission_plan(grid, &p.final_points(grid), &opts)?;
            serde_json::to_string_pretty(&plan)? + "\n"
        }
        OutputFormat::Svg => {
            let post = p.post.as_ref().map(|q| q.points.clone());
            let smooth = p.trajectory.as_ref().map(|t| smoothed_points(t, grid));
            svg::render(
                grid,
                &svg::SvgLayers {
                    grid_path: Some(&p.path.cells),
                    post_optimized: post.as_deref(),
                    smoothed: smooth.as_deref().filter(|s| !s.is_empty()),
                },
                args.svg_px,
            )
        }
    })
}

/// One batch query: its 1-based line and endpoints, or why the line is malformed.
type Query = (usize, Result<((i64, i64), (i64, i64)), String>);

/// Parses a queries file: `sx,sy,gx,gy` per line, `#` comments, blank lines skipped. Each
/// line stands alone: one that is not UTF-8 text or not four
/// numbers is an error on its line, and the others are still planned. A leading UTF-8
/// byte-order mark (spreadsheets on Windows write one) is skipped.
fn parse_queries(bytes: &[u8], file: &str) -> Vec<Query> {
    let bytes = bytes.strip_prefix(b"\xef\xbb\xbf").unwrap_or(bytes);
    let mut out = Vec::new();
    for (i, raw) in bytes.split(|&b| b == b'\n').enumerate() {
        let raw = match std::str::from_utf8(raw) {
            Ok(t) => t,
            Err(e) => {
                out.push((
                    i + 1,
                    Err(format!(
                        "{file}: line {}: not UTF-8 text (byte 0x{:02x} at column {})",
                        i + 1,
                        raw[e.valid_up_to()],
                        e.valid_up_to() + 1
                    )),
                ));
                continue;
            }
        };
        let line = raw.split('#').next().unwrap_or_default().trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let nums: Vec<Option<i64>> = fields.iter().map(|f| f.parse().ok()).collect();
        let q = match nums[..] {
            [Some(sx), Some(sy), Some(gx), Some(gy)] => Ok(((sx, sy), (gx, gy))),
            _ => Err(format!(
                "{file}: line {}: expected sx,sy,gx,gy (four whole numbers), got {line:?}",
                i + 1
            )),
        };
        out.push((i + 1, q));
    }
    out
}

fn write_output(out: Option<&Path>, text: &str) -> anyhow::Result<()> {
    match out {
        Some(p) => std::fs::write(p, text).with_context(|| format!("cannot write {}", p.display())),
        None => {
            let mut so = std::io::stdout().lock();
            so.write_all(text.as_bytes())
                .and_then(|_| so.flush())
                .context("cannot write to standard output")
        }
    }
}

pub fn run(args: PlanArgs) -> anyhow::Result<ExitCode> {
    let load = LoadOptions {
        uniform_risk: args
            .uniform_risk
            .unwrap_or(LoadOptions::default().uniform_risk),
        cell_size_m: args.cell_size_m,
        r_min: args.r_min,
    };
    let loaded = load_map(&args.map, &load)?;
    if args.uniform_risk.is_some() && !loaded.uses_uniform_risk {
        tracing::warn!(
            "--uniform-risk is ignored: {} carries its own risk-costs (only Moving AI .map and \
             trinary Nav2 maps have none)",
            args.map.display()
        );
    }
    let mut grid = loaded.grid;
    if let Some((lat, lon)) = args.geo_origin {
        if grid.geo().is_some() {
            tracing::warn!("--geo-origin replaces the map file's geo-reference");
        }
        grid.set_geo(Some(GeoRef::new(lat, lon)));
    }
    let k = args.k.unwrap_or(match args.algorithm {
        Algorithm::RiskAStar => 0.75,
        Algorithm::AStar | Algorithm::RaStar => 1.0,
    });
    let smooth = if args.smooth {
        let r = args
            .turn_radius_m
            .context("--smooth needs --turn-radius-m")?;
        let min = args.min_turn_radius_m.unwrap_or(r / 4.0);
        if min > r {
            bail!("--min-turn-radius-m {min} is larger than --turn-radius-m {r}");
        }
        Some(SmoothOptions {
            turn_radius_m: r,
            min_turn_radius_m: min,
        })
    } else {
        for (flag, given) in [
            ("--turn-radius-m", args.turn_radius_m.is_some()),
            ("--min-turn-radius-m", args.min_turn_radius_m.is_some()),
        ] {
            if given {
                tracing::warn!("{flag} has no effect without --smooth");
            }
        }
        None
    };
    let landmarks = match args.landmarks {
        None => None,
        Some(_) if args.algorithm != Algorithm::RiskAStar => bail!(
            "--landmarks guides riskastar only (its bounds are motion costs), not {}",
            args.algorithm
        ),
        Some(n) => {
            let t = Instant::now();
            let lm = Landmarks::build(&grid, n)
                .with_context(|| format!("cannot place {n} landmarks on {}", args.map.display()))?;
            Some((lm, ms_since(t)))
        }
    };
    if args.ra_weight.is_some() && args.algorithm != Algorithm::RaStar {
        tracing::warn!(
            "--ra-weight has no effect on {}: it weighs RA*'s risk term",
            args.algorithm
        );
    }
    if args.los_cost.is_some() && !args.post_opt {
        tracing::warn!("--los-cost has no effect without --post-opt");
    }
    if args.clearance_m.is_some() && !args.post_opt && !args.smooth {
        tracing::warn!("--clearance-m has no effect without --post-opt or --smooth");
    }
    let clearance_m = args
        .clearance_m
        .unwrap_or_else(|| smooth::flight_clearance_m(&grid));
    // The smoother needs its clearance below the smallest radius; the default yields to a
    // tight radius as the service's does, a clearance the user asked for is checked as given.
    let tuning = SmoothTuning {
        clearance_m: match (&smooth, args.clearance_m) {
            (Some(so), None) => clearance_m.min(0.5 * so.min_turn_radius_m),
            _ => clearance_m,
        },
        ..SmoothTuning::default()
    };
    let cfg = Config {
        opts: common::PlanOptions {
            algorithm: args.algorithm,
            k,
            ra_weight: args.ra_weight.unwrap_or(1.0),
        },
        landmarks,
        max_expansions: args.max_expansions,
        post_opt: args
            .post_opt
            .then_some(match args.los_cost.unwrap_or(LosCostArg::Exact) {
                LosCostArg::Exact => LosCost::Exact,
                LosCostArg::Sampled => LosCost::Sampled,
            }),
        smooth,
        clearance_m,
        tuning,
    };
    if let Some(so) = &cfg.smooth {
        for (what, r) in [
            ("--turn-radius-m", so.turn_radius_m),
            ("--min-turn-radius-m (default R / 4)", so.min_turn_radius_m),
        ] {
            crate::planning::check_turn_radius(&grid, what, r).map_err(anyhow::Error::msg)?;
        }
        // The smoother's own rule; the other knobs are its defaults, so only the clearance
        // can break it here.
        if let Err(e) = cfg.tuning.validate(so) {
            bail!(
                "--clearance-m {} must be below the smallest turn radius, --min-turn-radius-m \
                 (default R / 4) = {} m ({e})",
                crate::planning::fmt_num(cfg.tuning.clearance_m),
                crate::planning::fmt_num(so.min_turn_radius_m)
            );
        }
    }
    let mut searcher = Searcher::new();

    if let Some(qpath) = &args.queries {
        if args.format != OutputFormat::Json {
            bail!("--queries prints one JSON line per query: use --format json (the default)");
        }
        let bytes = std::fs::read(qpath)
            .with_context(|| format!("cannot read queries file {}", qpath.display()))?;
        let name = qpath.display().to_string();
        let mut out = String::new();
        let mut failed = 0usize;
        let queries = parse_queries(&bytes, &name);
        for (line, q) in &queries {
            let res = q
                .clone()
                .map_err(anyhow::Error::msg)
                .and_then(|(s, g)| plan_one(&grid, &mut searcher, s, g, &cfg));
            let v = match res {
                Ok(p) => p.to_json(&grid, &cfg),
                Err(e) => {
                    failed += 1;
                    tracing::debug!("{name}: line {line}: {e:#}");
                    json!({ "error": format!("{e:#}") })
                }
            };
            out.push_str(&serde_json::to_string(&v)?);
            out.push('\n');
        }
        write_output(args.out.as_deref(), &out)?;
        if failed > 0 {
            eprintln!("{failed} of {} queries failed", queries.len());
            return Ok(ExitCode::from(2));
        }
        return Ok(ExitCode::SUCCESS);
    }

    let (Some(start), Some(goal)) = (args.start, args.goal) else {
        bail!("give --start X,Y and --goal X,Y, or --queries FILE.csv");
    };
    let planned = plan_one(&grid, &mut searcher, start, goal, &cfg)?;
    let text = render(&grid, &planned, &cfg, &args)?;
    write_output(args.out.as_deref(), &text)?;
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_and_numbers_parse_with_clear_errors() {
        assert_eq!(parse_xy("3,4"), Ok((3, 4)));
        assert_eq!(parse_xy(" -1 , 2"), Ok((-1, 2)));
        assert!(
            parse_xy("3")
                .unwrap_err()
                .contains("expected a cell as X,Y")
        );
        assert!(parse_xy("3,a").unwrap_err().contains("y \"a\""));
        assert!(parse_k("-1").unwrap_err().contains("k must be >= 0"));
        assert!(parse_k("nan").is_err());
        assert_eq!(parse_k("0"), Ok(0.0));
        assert!(parse_open_unit("1").is_err());
        assert!(parse_lat_lon("45.1,7.6").is_ok());
        assert!(parse_lat_lon("95,7.6").is_err());
    }

    #[test]
    fn queries_file_lines() {
        let q = parse_queries(
            b"# header\n1,2,3,4\n\n 5 , 6,7,8 # trailing\r\n1,2,3\n",
            "q.csv",
        );
        assert_eq!(q.len(), 3);
        assert_eq!(q[0], (2, Ok(((1, 2), (3, 4)))));
        assert_eq!(q[1], (4, Ok(((5, 6), (7, 8)))));
        assert_eq!(q[2].0, 5);
        assert!(q[2].1.as_ref().unwrap_err().contains("q.csv: line 5"));
    }

    #[test]
    fn a_queries_file_with_a_bom_or_a_line_that_is_not_utf8() {
        let q = parse_queries(b"\xef\xbb\xbf1,2,3,4\r\n\xff,1\n5,6,7,8\n", "q.csv");
        assert_eq!(q.len(), 3);
        assert_eq!(q[0], (1, Ok(((1, 2), (3, 4)))));
        assert_eq!(
            q[1],
            (
                2,
                Err("q.csv: line 2: not UTF-8 text (byte 0xff at column 1)".to_string())
            )
        );
        assert_eq!(q[2], (3, Ok(((5, 6), (7, 8)))));
    }

    #[test]
    fn svg_size_is_bounded() {
        assert_eq!(parse_svg_px("1024"), Ok(1024));
        assert!(parse_svg_px("0").unwrap_err().contains("from 16 to 16384"));
        assert!(parse_svg_px("100000").is_err());
    }
}
