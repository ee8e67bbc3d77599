//! On-line repair (paper Sec. 4): the shared report type and one entry point that a planner
//! service calls per UAV, whatever the method — Borderland ([`crate::borderland`], local,
//! keeps no state), D* Lite ([`crate::dstar_lite`], optimal, keeps a search per UAV) or a full
//! riskA* from the current position (the reference every repair is measured against).
//!
//! The current path is the polyline the UAV flies, from its position on
//! ([`CurrentPath`]); the answer is again a polyline starting exactly at that position.

use serde::{Deserialize, Serialize};

use crate::borderland::{self, BorderlandOptions, BorderlandWorkspace};
use crate::delta::DiffMap;
use crate::dstar_lite::{DStarError, DStarLite};
use crate::grid::{Cell, Point, RiskGrid};
use crate::los;
use crate::path::{GridPath, Polyline};
use crate::postopt::{LosCost, post_optimize_with_clearance};
use crate::search::{Budget, PlanError, PlanOptions, Searcher};

/// How a repair ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// The path was kept as it was (no change touched it, or every repair was discarded).
    Unchanged,
    /// At least one stretch was replaced (or, for D* Lite / riskA*, a new path was planned).
    Repaired,
    /// No local repair existed: a full riskA* from the position replaced the path.
    Fallback,
    /// No path from the position to the goal exists on the new map.
    NoSolution,
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Unchanged => "unchanged",
            Self::Repaired => "repaired",
            Self::Fallback => "fallback",
            Self::NoSolution => "no_solution",
        })
    }
}

/// Which Borderland branch (Alg. 3) produced a stretch's candidate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "branch")]
pub enum Branch {
    /// Lines 9-11: the position was inside the changed area; escaped through `x_esc`.
    Escape,
    /// Line 13: round the changed area inside its border land.
    Circumnavigate,
    /// Lines 15-16: the way round was cut; the area was reduced `steps` times.
    Reduce { steps: u32 },
    /// Lines 17-18: the area holds no-fly cells; riskA* in a window of `margin` cells round it.
    NoFlyWindow { margin: u32 },
    /// Lines 17-18, last resort: riskA* between the stretch's ends on the whole map.
    WholeMap,
    /// Beyond the paper: riskA* in a window of `margin` cells round the area and the stretch
    /// (through the area at its new costs) was cheaper than the border-land candidate.
    LocalWindow { margin: u32 },
    /// No candidate was found for the stretch.
    None,
}

/// What happened to one repaired stretch `S[x_a, x_b]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StretchReport {
    /// Segments `first..=last` of the current path after densification (points at most one
    /// cell apart; segment `i` joins points `i` and `i + 1`; a grid path's straight moves are
    /// not split).
    pub first_segment: usize,
    pub last_segment: usize,
    /// Cells of the involved changed area (M_diff = 1, 8-connected).
    pub area_cells: usize,
    /// Whether the area holds no-fly cells.
    pub area_has_no_fly: bool,
    pub branch: Branch,
    /// True when the new stretch replaced the old one.
    pub replaced: bool,
    /// Cost of the old stretch on the new map (infinite once it is no longer flyable: then
    /// any flyable candidate replaces it), and whether it is still flyable.
    pub old_cost: f64,
    pub old_clear: bool,
    /// Cost of the candidate as searched (the cell chain between the stretch's ends), and
    /// after post-optimization (the figure compared with `old_cost`), if any.
    pub raw_cost: Option<f64>,
    pub new_cost: Option<f64>,
}

/// The report of one repair (every method fills what applies to it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RepairReport {
    /// Stretches of the path inside M_diff (after merging runs that touch the same area).
    pub segments_found: usize,
    /// Stretches replaced by a new one.
    pub repaired: usize,
    /// Stretches whose candidate cost more than the old one on the new map, and was dropped.
    pub discarded: usize,
    /// Search nodes expanded (all local searches, or the full search). A local search whose
    /// answer came from another repair of the same map change ([`crate::memo`]) counts the
    /// expansions it took there: this is the work behind the answer.
    pub expanded: u64,
    /// Local searches and post-optimized stretches taken from the map change's memo instead
    /// of being computed again ([`crate::memo::RepairMemo`]).
    #[serde(default)]
    pub shared: u64,
    /// Cells visited outside searches (flood fill of areas, border-land rings, escapes). A
    /// search answered from the map change's memo builds no rings, so they are not counted.
    pub cells_visited: u64,
    /// Cost of the old path (from the position on) on the new map; when it now touches a
    /// no-fly cell `old_path_valid` is false and the cost counts such cells at 1.
    pub old_cost_on_new_map: f64,
    pub old_path_valid: bool,
    /// Cost of the returned path on the new map (`None`: no solution).
    pub new_cost: Option<f64>,
    pub outcome: Outcome,
    pub stretches: Vec<StretchReport>,
}

impl RepairReport {
    pub(crate) fn new(old_cost: f64, old_valid: bool) -> Self {
        Self {
            segments_found: 0,
            repaired: 0,
            discarded: 0,
            expanded: 0,
            shared: 0,
            cells_visited: 0,
            old_cost_on_new_map: old_cost,
            old_path_valid: old_valid,
            new_cost: None,
            outcome: Outcome::Unchanged,
            stretches: Vec::new(),
        }
    }
}

/// A repaired path (`None` when there is no solution) and its report.
#[derive(Debug, Clone, PartialEq)]
pub struct Repaired {
    pub path: Option<Polyline>,
    pub report: RepairReport,
}

/// Why a repair could not even start (bad input or an exhausted budget). "No path exists"
/// is not an error: it is [`Outcome::NoSolution`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RepairError {
    #[error("the current path has no points")]
    EmptyPath,
    #[error("position ({x_m:.3} m, {y_m:.3} m) is outside the map")]
    PositionOutside { x_m: f64, y_m: f64 },
    #[error("point {index} of the current path is outside the map")]
    PathOutside { index: usize },
    #[error("position cell {0} is a no-fly cell on the new map: no path can start there")]
    PositionInNoFly(Cell),
    #[error("goal cell {0} is outside the map")]
    GoalOutside(Cell),
    #[error("the current path ends in cell {end}, not at the goal {goal}")]
    PathMissesGoal { end: Cell, goal: Cell },
    #[error("repair budget exhausted after {expanded} expansions")]
    BudgetExhausted { expanded: u64 },
    #[error("repair cancelled after {expanded} expansions")]
    Cancelled { expanded: u64 },
    #[error("invalid option: {0}")]
    BadOption(String),
    #[error("D* Lite: {0}")]
    DStar(#[from] DStarError),
}

/// The path the UAV is flying, from its current position on: `points[0]` is the position
/// (anywhere in its cell), the last point the goal cell's centre. A grid path is the polyline
/// through its cell centres ([`CurrentPath::from_cells`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurrentPath {
    pub points: Vec<Point>,
}

impl CurrentPath {
    pub fn new(points: Vec<Point>) -> Self {
        Self { points }
    }
    pub fn from_cells(grid: &RiskGrid, cells: &[Cell]) -> Self {
        Self {
            points: cells.iter().map(|&c| grid.cell_center(c)).collect(),
        }
    }
    /// The remaining path once the UAV is at `pos` on segment `seg` (from `points[seg]` to
    /// `points[seg + 1]`).
    pub fn from_position(&self, seg: usize, pos: Point) -> Self {
        let mut pts = vec![pos];
        pts.extend_from_slice(&self.points[(seg + 1).min(self.points.len())..]);
        pts.dedup_by(|a, b| a.dist(*b) < 1e-12);
        Self { points: pts }
    }
}

/// The repair method a UAV uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum RepairMethod {
    #[default]
    Borderland,
    DStarLite,
    RiskAStar,
}

impl std::str::FromStr for RepairMethod {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().replace(['-', '_', '*'], "").as_str() {
            "borderland" => Ok(Self::Borderland),
            "dstarlite" | "dstar" | "dlite" => Ok(Self::DStarLite),
            "riskastar" | "riska" | "full" => Ok(Self::RiskAStar),
            _ => Err(format!(
                "unknown repair method {s:?}: expected borderland, dstarlite or riskastar"
            )),
        }
    }
}

impl std::fmt::Display for RepairMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Borderland => "borderland",
            Self::DStarLite => "dstarlite",
            Self::RiskAStar => "riskastar",
        })
    }
}

/// Options of a repair.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RepairOptions {
    /// riskA* options of every search (local and full).
    pub plan: PlanOptions,
    /// Post-optimize new stretches (Borderland) / new paths (D* Lite, riskA*).
    pub post_optimize: bool,
    pub los: LosCost,
    /// Room, in metres, post-optimized shortcuts keep from no-fly cells
    /// ([`crate::postopt::post_optimize_with_clearance`]); 0 is the paper's Alg. 2.
    pub clearance_m: f64,
    pub borderland: BorderlandOptions,
}

impl Default for RepairOptions {
    fn default() -> Self {
        Self {
            plan: PlanOptions::default(),
            post_optimize: true,
            los: LosCost::Exact,
            clearance_m: 0.0,
            borderland: BorderlandOptions::default(),
        }
    }
}

/// Per-UAV repair state: reusable search arrays, and the D* Lite search when that method is
/// used (its memory is documented in [`crate::dstar_lite`]).
#[derive(Debug, Default)]
pub struct RepairContext {
    pub borderland: BorderlandWorkspace,
    pub dstar: Option<DStarLite>,
}

impl RepairContext {
    pub fn new() -> Self {
        Self::default()
    }
    /// Bytes of per-UAV state held now.
    pub fn memory_bytes(&self) -> usize {
        self.borderland.memory_bytes() + self.dstar.as_ref().map_or(0, |d| d.memory_bytes())
    }
}

/// Repairs `path` after the map became `grid` with differential map `diff`.
///
/// - Borderland: see [`crate::borderland::repair`].
/// - D* Lite: uses `ctx.dstar` if it exists for this goal (moves its start to the position's
///   cell, feeds it every cell of `grid` that differs from its snapshot, repairs); otherwise
///   starts a new search on `grid`. The grid path is post-optimized; should it touch a no-fly
///   cell, a full riskA* replaces it (outcome `Fallback`).
/// - riskA*: a full search from the position's cell, post-optimized.
#[allow(clippy::too_many_arguments)]
pub fn repair(
    method: RepairMethod,
    ctx: &mut RepairContext,
    grid: &RiskGrid,
    diff: &DiffMap,
    path: &CurrentPath,
    goal: Cell,
    opts: &RepairOptions,
    budget: &Budget<'_>,
) -> Result<Repaired, RepairError> {
    match method {
        RepairMethod::Borderland => {
            borderland::repair(&mut ctx.borderland, grid, diff, path, goal, opts, budget)
        }
        RepairMethod::RiskAStar => {
            let (pos, pos_cell, old_cost, old_valid) = prepare(grid, path, goal)?;
            let mut report = RepairReport::new(old_cost, old_valid);
            let r = full_replan(
                &mut ctx.borderland.searcher,
                grid,
                pos,
                pos_cell,
                goal,
                opts,
                budget,
            )?;
            finish_full(r, &mut report, Outcome::Repaired)
        }
        RepairMethod::DStarLite => {
            let (pos, pos_cell, old_cost, old_valid) = prepare(grid, path, goal)?;
            let mut report = RepairReport::new(old_cost, old_valid);
            let reuse = ctx.dstar.as_ref().is_some_and(|d| d.goal() == goal);
            if !reuse {
                ctx.dstar = Some(DStarLite::new(grid, pos_cell, goal)?);
            }
            let d = ctx
                .dstar
                .as_mut()
                .ok_or(RepairError::BadOption("D* Lite state missing".into()))?;
            d.move_start(pos_cell)?;
            if reuse {
                // The whole map, not only `diff`: a service repairs a UAV only when a change
                // touches its path, so changes that did not (a new no-fly block elsewhere)
                // were never fed to this search. `update_rect` compares every cell with the
                // search's snapshot and feeds only those that differ, so this stays exact
                // whatever the history, for one comparison per cell.
                d.update_rect(grid, 0, 0, grid.width() - 1, grid.height() - 1)?;
            }
            let st = d.compute_shortest_path(budget).map_err(|e| match e {
                DStarError::BudgetExhausted { expanded } => {
                    RepairError::BudgetExhausted { expanded }
                }
                DStarError::Cancelled { expanded } => RepairError::Cancelled { expanded },
                other => RepairError::DStar(other),
            })?;
            report.expanded = st.expanded;
            match d.path() {
                Ok(gp) => {
                    let pl = finish_grid_path(grid, pos, &gp, opts);
                    if !path_is_clear(grid, &pl.points) {
                        // Never hand out a path through a no-fly cell, whatever went wrong
                        // with the incremental state: replan from scratch instead.
                        let r = full_replan(
                            &mut ctx.borderland.searcher,
                            grid,
                            pos,
                            pos_cell,
                            goal,
                            opts,
                            budget,
                        )?;
                        return finish_full(r, &mut report, Outcome::Fallback);
                    }
                    report.new_cost = Some(pl.cost);
                    report.outcome = Outcome::Repaired;
                    Ok(Repaired {
                        path: Some(pl),
                        report,
                    })
                }
                Err(DStarError::NoPath { .. }) => {
                    report.outcome = Outcome::NoSolution;
                    Ok(Repaired { path: None, report })
                }
                Err(e) => Err(e.into()),
            }
        }
    }
}

/// Checks the inputs common to every method; returns the position, its cell, and the old
/// path's cost and validity on the new map.
pub(crate) fn prepare(
    grid: &RiskGrid,
    path: &CurrentPath,
    goal: Cell,
) -> Result<(Point, Cell, f64, bool), RepairError> {
    let p = prepare_segments(grid, path, goal)?;
    Ok((p.pos, p.pos_cell, p.old_cost, p.old_valid()))
}

/// The held path checked and measured on the new map, segment by segment.
pub(crate) struct Prepared {
    pub pos: Point,
    pub pos_cell: Cell,
    /// [`crate::path::polyline_metrics`]'s cost of the whole path, summed in the same order.
    pub old_cost: f64,
    /// Its length, likewise.
    pub old_length_m: f64,
    /// `seg_cost[k]` is [`los::exact_cost`] of segment `k`, the sum's terms: a splice that
    /// keeps segment `k` as it is can take its cost and safety from here instead of walking it
    /// again.
    pub seg_cost: Vec<f64>,
    /// `seg_clear[k]` is [`los::segment_is_clear`] of segment `k`.
    pub seg_clear: Vec<bool>,
}

impl Prepared {
    /// [`path_is_clear`] of the whole path. A one-point path has no segment: its cell,
    /// flyable (checked by [`prepare_segments`]), is all there is.
    pub fn old_valid(&self) -> bool {
        self.seg_clear.iter().all(|&c| c)
    }
}

/// [`prepare`], keeping each segment's cost and safety on the new map.
pub(crate) fn prepare_segments(
    grid: &RiskGrid,
    path: &CurrentPath,
    goal: Cell,
) -> Result<Prepared, RepairError> {
    let pos = *path.points.first().ok_or(RepairError::EmptyPath)?;
    let pos_cell = grid.cell_at(pos).ok_or(RepairError::PositionOutside {
        x_m: pos.x_m,
        y_m: pos.y_m,
    })?;
    if !grid.contains(goal.x as i64, goal.y as i64) {
        return Err(RepairError::GoalOutside(goal));
    }
    for (i, p) in path.points.iter().enumerate() {
        if grid.cell_at(*p).is_none() {
            return Err(RepairError::PathOutside { index: i });
        }
    }
    let end = path
        .points
        .last()
        .and_then(|&p| grid.cell_at(p))
        .ok_or(RepairError::EmptyPath)?;
    if end != goal {
        return Err(RepairError::PathMissesGoal { end, goal });
    }
    if grid.is_no_fly(pos_cell) {
        return Err(RepairError::PositionInNoFly(pos_cell));
    }
    let n = path.points.len() - 1;
    let (mut seg_cost, mut seg_clear) = (Vec::with_capacity(n), Vec::with_capacity(n));
    let (mut old_cost, mut old_length_m) = (0.0, 0.0);
    for w in path.points.windows(2) {
        let c = los::exact_cost(grid, w[0], w[1]).ok_or(RepairError::PathOutside { index: n })?;
        old_cost += c;
        old_length_m += w[0].dist(w[1]);
        seg_cost.push(c);
        seg_clear.push(los::segment_is_clear(grid, w[0], w[1]));
    }
    Ok(Prepared {
        pos,
        pos_cell,
        old_cost,
        old_length_m,
        seg_cost,
        seg_clear,
    })
}

/// True when every segment stays in the map and touches no no-fly cell (and so does a
/// one-point path's cell).
pub fn path_is_clear(grid: &RiskGrid, points: &[Point]) -> bool {
    match points {
        [] => false,
        [p] => grid.cell_at(*p).is_some_and(|c| !grid.is_no_fly(c)),
        _ => points
            .windows(2)
            .all(|w| los::segment_is_clear(grid, w[0], w[1])),
    }
}

/// Turns a grid path from the position's cell into the polyline the UAV flies: the exact
/// position first, then the cell centres, post-optimized when enabled.
pub fn finish_grid_path(
    grid: &RiskGrid,
    pos: Point,
    gp: &GridPath,
    opts: &RepairOptions,
) -> Polyline {
    let mut pts = Vec::with_capacity(gp.cells.len() + 1);
    pts.push(pos);
    pts.extend(gp.cells.iter().map(|&c| grid.cell_center(c)));
    pts.dedup_by(|a, b| a.dist(*b) < 1e-12);
    let pl = if opts.post_optimize {
        Some(post_optimize_with_clearance(
            grid,
            &pts,
            opts.los,
            opts.clearance_m,
        ))
    } else {
        Polyline::new(grid, pts)
    };
    match pl {
        Some(p) if path_is_clear(grid, &p.points) => p,
        // The position-to-centre glue can only fail to be clear when the position sits on a
        // cell edge next to a no-fly cell; fly the cell centres then.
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

/// The result of a full riskA* replan.
pub(crate) enum FullResult {
    Path(Polyline, u64),
    NoPath(u64),
}

/// Full riskA* from the position's cell to the goal on the whole map, post-optimized.
pub(crate) fn full_replan(
    searcher: &mut Searcher,
    grid: &RiskGrid,
    pos: Point,
    pos_cell: Cell,
    goal: Cell,
    opts: &RepairOptions,
    budget: &Budget<'_>,
) -> Result<FullResult, RepairError> {
    match searcher.search(
        grid,
        pos_cell,
        goal,
        &opts.plan,
        &crate::search::Everywhere,
        budget,
    ) {
        Ok(gp) => {
            let pl = finish_grid_path(grid, pos, &gp, opts);
            Ok(FullResult::Path(pl, gp.expanded))
        }
        Err(PlanError::NoPath { expanded, .. }) => Ok(FullResult::NoPath(expanded)),
        Err(PlanError::GoalInNoFly(_)) => Ok(FullResult::NoPath(0)),
        Err(e) => Err(map_plan_error(e)),
    }
}

pub(crate) fn map_plan_error(e: PlanError) -> RepairError {
    match e {
        PlanError::BudgetExhausted { expanded } => RepairError::BudgetExhausted { expanded },
        PlanError::Cancelled { expanded } => RepairError::Cancelled { expanded },
        PlanError::StartInNoFly(c) => RepairError::PositionInNoFly(c),
        other => RepairError::BadOption(other.to_string()),
    }
}

pub(crate) fn finish_full(
    r: FullResult,
    report: &mut RepairReport,
    outcome: Outcome,
) -> Result<Repaired, RepairError> {
    match r {
        FullResult::Path(pl, exp) => {
            report.expanded += exp;
            report.new_cost = Some(pl.cost);
            report.outcome = outcome;
            Ok(Repaired {
                path: Some(pl),
                report: report.clone(),
            })
        }
        FullResult::NoPath(exp) => {
            report.expanded += exp;
            report.new_cost = None;
            report.outcome = Outcome::NoSolution;
            Ok(Repaired {
                path: None,
                report: report.clone(),
            })
        }
    }
}

/// Kinds of map change used by the Monte Carlo campaigns and property tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChangeKind {
    /// A smooth bump of risk (a gathering crowd), capped below no-fly.
    RiskBlob,
    /// A new no-fly rectangle (a temporary restriction).
    NoFlyRect,
    /// Risk drops (a crowd leaves): Borderland ignores it, D* Lite and riskA* may gain.
    RiskDrop,
}

impl ChangeKind {
    pub const ALL: [ChangeKind; 3] = [Self::RiskBlob, Self::NoFlyRect, Self::RiskDrop];
}

impl std::fmt::Display for ChangeKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::RiskBlob => "risk_blob",
            Self::NoFlyRect => "no_fly_rect",
            Self::RiskDrop => "risk_drop",
        })
    }
}

/// A random change of `kind` centred on `at` with a size of about `radius` cells, as a patch
/// of new values (use it in a [`crate::MapDelta`] or write it into a copy of the grid).
/// Cells in `keep` (the UAV's position, the goal) are left as they are.
pub fn random_change(
    grid: &RiskGrid,
    at: Cell,
    kind: ChangeKind,
    radius: u32,
    rng: &mut crate::rng::SplitMix64,
    keep: &[Cell],
) -> crate::delta::Patch {
    let r = radius.max(1) as i64;
    let (hw, hh) = match kind {
        ChangeKind::NoFlyRect => {
            // Elongated across the way more often than not.
            let a = (r as f64 * rng.range_f64(0.25, 0.7)).ceil() as i64;
            let b = (r as f64 * rng.range_f64(0.6, 1.6)).ceil() as i64;
            if rng.below(2) == 0 { (a, b) } else { (b, a) }
        }
        _ => (r, r),
    };
    let x0 = (at.x as i64 - hw).max(0) as u32;
    let y0 = (at.y as i64 - hh).max(0) as u32;
    let x1 = (at.x as i64 + hw).min(grid.width() as i64 - 1) as u32;
    let y1 = (at.y as i64 + hh).min(grid.height() as i64 - 1) as u32;
    let (pw, ph) = (x1 - x0 + 1, y1 - y0 + 1);
    let amp = rng.range_f64(0.3, 0.8);
    let factor = rng.range_f64(0.15, 0.5);
    let sigma = (r as f64 * 0.5).max(0.75);
    let mut values = Vec::with_capacity((pw * ph) as usize);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let c = Cell::new(x, y);
            let old = grid.risk(c);
            let d2 = ((x as f64 - at.x as f64).powi(2) + (y as f64 - at.y as f64).powi(2))
                / (sigma * sigma);
            let v = if keep.contains(&c) {
                old
            } else {
                match kind {
                    ChangeKind::RiskBlob if old < 1.0 && d2 <= 4.0 => {
                        (old + amp * (-0.5 * d2).exp()).min(0.95).max(old)
                    }
                    ChangeKind::NoFlyRect => 1.0,
                    ChangeKind::RiskDrop if old < 1.0 && d2 <= 4.0 => {
                        old * (1.0 - (1.0 - factor) * (-0.5 * d2).exp())
                    }
                    _ => old,
                }
            };
            values.push(v as f32);
        }
    }
    crate::delta::Patch {
        x0,
        y0,
        width: pw,
        height: ph,
        values,
    }
}

/// A point at arc length `s` (metres) along a polyline, and the index of its segment.
pub fn point_at_length(points: &[Point], s: f64) -> (usize, Point) {
    let mut left = s.max(0.0);
    for (i, w) in points.windows(2).enumerate() {
        let d = w[0].dist(w[1]);
        if left <= d && d > 0.0 {
            return (i, w[0].lerp(w[1], left / d));
        }
        left -= d;
    }
    let last = points.len().saturating_sub(1);
    (last.saturating_sub(1), points[last])
}
