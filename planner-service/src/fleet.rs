//! The planner's fleet state: per UAV the held path (with its revision), the latest reported
//! state, the encoding it speaks, its liveliness, and its repair state. A plain struct whose
//! methods return what to publish, so the whole repair policy is testable without Zenoh:
//!
//! - [`Fleet::hold`] stores a freshly planned path under a new revision;
//! - [`Fleet::on_map_change`] checks every held path against `M_diff` from the UAV's
//!   *predicted* pose (its last reported pose advanced along the path by speed x (latency +
//!   age of the report)) and repairs only the paths the change touches, starting exactly
//!   there with the UAV's heading;
//! - liveliness: a UAV whose token is gone is forgotten after a grace period.
//!
//! The repairs of one map change are shared by a few threads (one per core by default), each
//! with its own [`RepairWorkspace`] (full-grid search arrays, reused from change to change);
//! a UAV holds only its path and, with D* Lite, its D* Lite search. Results are applied in UAV
//! id order, so the updates and their revisions are the same whatever the number of threads,
//! and each update is handed out as soon as it and those before it are done and their
//! threads have handed them over, in batches of up to 16 ([`Fleet::on_map_change_with`]).
//!
//! Time is passed in (seconds on the service's monotonic clock) through [`Clock`].

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use common::delta::{DiffMap, VersionedMap};
use common::dstar_lite::DStarLite;
use common::grid::{Cell, Point, RiskGrid};
use common::memo::{MemoStats, RepairMemo};
use common::path::Polyline;
use common::repair::{
    self as repair, CurrentPath, Outcome, RepairContext, RepairError, RepairMethod, RepairOptions,
};
use common::search::{Budget, Everywhere, PlanOptions, Searcher};
use common::smooth::Pose;
use common::wire::{
    Goal, PathReason, PathUpdate, PlannedPath, RequestOptions, UavId, UavMode, UavState,
    WireEncoding,
};

use crate::config::RepairKind;
use crate::planning::{self, SmoothSettings};

/// Seconds on a monotonic clock.
pub trait Clock: Sync {
    fn now_s(&self) -> f64;
}

/// What a repair produced.
#[derive(Debug)]
enum RepairResult {
    /// The old path is kept.
    Unchanged,
    /// A new path from the position (`points[0]`) to the goal.
    NewPath {
        poly: Polyline,
        cells: Vec<Cell>,
        expanded: u64,
        reason: PathReason,
    },
    /// No path from the position to the goal exists on the new map.
    NoSolution,
    /// The repair could not run (budget, bad input).
    Failed(String),
}

/// Reusable search arrays of one repair thread: the workspace of Borderland and riskA*
/// repairs, and a searcher for full replans. Their arrays cover the whole grid (about 1 MiB
/// on 339 x 131), are allocated at the thread's first repair and are kept for the next map
/// change. No UAV owns one: Borderland and riskA* keep nothing between repairs; only D* Lite
/// keeps a search per UAV ([`Uav::dstar`]), lent to the workspace for its repair.
#[derive(Debug, Default)]
pub struct RepairWorkspace {
    ctx: RepairContext,
    full: Option<Searcher>,
}

impl RepairWorkspace {
    /// Bytes held by this workspace's arrays.
    pub fn memory_bytes(&self) -> usize {
        self.ctx.memory_bytes() + self.full.as_ref().map_or(0, Searcher::memory_bytes)
    }
}

/// Which search repairs a path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Engine {
    /// The configured method (Borderland, D* Lite or riskA*).
    Configured,
    /// A full riskA* replan from the position (holding UAVs, a new map): the reference every
    /// local repair is measured against, and the fallback of the others.
    Full,
}

impl Engine {
    /// The search's name in logs.
    fn what(self) -> &'static str {
        match self {
            Engine::Configured => "repair",
            Engine::Full => "full replan",
        }
    }
}

fn method_of(kind: RepairKind) -> RepairMethod {
    match kind {
        RepairKind::Borderland => RepairMethod::Borderland,
        RepairKind::Dstarlite => RepairMethod::DStarLite,
        RepairKind::Riskastar => RepairMethod::RiskAStar,
    }
}

/// Repairs the remaining path `remaining` (from the position on) to `goal` with `engine`, in
/// the thread's workspace `ws`; `dstar` is the UAV's own D* Lite search.
#[allow(clippy::too_many_arguments)]
fn run_repair(
    engine: Engine,
    kind: RepairKind,
    ws: &mut RepairWorkspace,
    dstar: &mut Option<DStarLite>,
    grid: &RiskGrid,
    diff: &DiffMap,
    remaining: &[Point],
    goal_cell: Cell,
    goal: Point,
    opts: &PlanOptions,
    post_opt: bool,
    budget: &Budget<'_>,
) -> RepairResult {
    match engine {
        Engine::Full => full_replan(
            ws.full.get_or_insert_with(Searcher::new),
            grid,
            remaining,
            goal_cell,
            goal,
            opts,
            post_opt,
            budget,
        ),
        Engine::Configured => core_repair(
            method_of(kind),
            ws,
            dstar,
            grid,
            diff,
            remaining,
            goal_cell,
            goal,
            opts,
            post_opt,
            budget,
        ),
    }
}

#[allow(clippy::too_many_arguments)]
fn full_replan(
    searcher: &mut Searcher,
    grid: &RiskGrid,
    remaining: &[Point],
    goal_cell: Cell,
    goal: Point,
    opts: &PlanOptions,
    post_opt: bool,
    budget: &Budget<'_>,
) -> RepairResult {
    let Some(&pos) = remaining.first() else {
        return RepairResult::Failed("empty path".into());
    };
    let Some(start) = grid.cell_at(pos) else {
        return RepairResult::Failed(format!(
            "position ({:.3}, {:.3}) m is outside the map",
            pos.x_m, pos.y_m
        ));
    };
    match searcher.search(grid, start, goal_cell, opts, &Everywhere, budget) {
        Ok(gp) => {
            let poly = planning::grid_path_polyline(grid, pos, &gp, goal, post_opt);
            RepairResult::NewPath {
                poly,
                cells: gp.cells,
                expanded: gp.expanded,
                reason: PathReason::RepairedFull,
            }
        }
        Err(common::search::PlanError::NoPath { .. })
        | Err(common::search::PlanError::StartInNoFly(_))
        | Err(common::search::PlanError::GoalInNoFly(_)) => RepairResult::NoSolution,
        Err(e) => RepairResult::Failed(e.to_string()),
    }
}

/// The repairs of `common::repair` (Borderland, D* Lite, riskA*).
#[allow(clippy::too_many_arguments)]
fn core_repair(
    method: RepairMethod,
    ws: &mut RepairWorkspace,
    dstar: &mut Option<DStarLite>,
    grid: &RiskGrid,
    diff: &DiffMap,
    remaining: &[Point],
    goal_cell: Cell,
    goal: Point,
    opts: &PlanOptions,
    post_opt: bool,
    budget: &Budget<'_>,
) -> RepairResult {
    let path = CurrentPath::new(remaining.to_vec());
    let ropts = RepairOptions {
        plan: *opts,
        post_optimize: post_opt,
        // Room for the curve smoothed along it afterwards (`planning::resmooth`).
        clearance_m: common::smooth::flight_clearance_m(grid),
        ..RepairOptions::default()
    };
    // D* Lite's search belongs to the UAV: lend it to the workspace for this repair.
    let lend = method == RepairMethod::DStarLite;
    if lend {
        std::mem::swap(&mut ws.ctx.dstar, dstar);
    }
    let r = repair::repair(
        method,
        &mut ws.ctx,
        grid,
        diff,
        &path,
        goal_cell,
        &ropts,
        budget,
    );
    if lend {
        std::mem::swap(&mut ws.ctx.dstar, dstar);
    }
    let r = match r {
        Ok(r) => r,
        Err(RepairError::PositionInNoFly(_)) => return RepairResult::NoSolution,
        Err(e) => return RepairResult::Failed(e.to_string()),
    };
    let reason = match (method, r.report.outcome) {
        (_, Outcome::Fallback) | (RepairMethod::RiskAStar, _) => PathReason::RepairedFull,
        (RepairMethod::Borderland, _) => PathReason::RepairedBorderland,
        (RepairMethod::DStarLite, _) => PathReason::RepairedDstarLite,
    };
    match (r.report.outcome, r.path) {
        (Outcome::Unchanged, _) => RepairResult::Unchanged,
        (Outcome::NoSolution, _) | (_, None) => RepairResult::NoSolution,
        (_, Some(mut poly)) => {
            // Searches end at the goal cell's centre; finish at the requested point (in the
            // same, flyable cell, so the last leg stays clear).
            if poly.points.last().is_some_and(|l| l.dist(goal) > 1e-9)
                && grid.cell_at(goal) == Some(goal_cell)
            {
                let mut pts = poly.points.clone();
                pts.push(goal);
                if let Some(p) = Polyline::new(grid, pts)
                    && planning::path_is_clear(grid, &p.points)
                {
                    poly = p;
                }
            }
            let cells = common::los::polyline_cells(grid, &poly.points);
            RepairResult::NewPath {
                poly,
                cells,
                expanded: r.report.expanded,
                reason,
            }
        }
    }
}

/// Settings of the fleet logic.
#[derive(Debug, Clone, Copy)]
pub struct FleetConfig {
    pub repair: RepairKind,
    pub smooth: SmoothSettings,
    /// Seconds between our update and the UAV acting on it.
    pub prediction_latency_s: f64,
    /// States older than this are not extrapolated further (seconds).
    pub max_state_age_s: f64,
    pub uav_grace_s: f64,
    pub repair_timeout_s: f64,
    pub max_expansions: u64,
    pub max_uavs: usize,
    /// Threads that share the repairs of one map change, each with its own
    /// [`RepairWorkspace`]; 0 = one per core. The updates and their revisions do not depend on
    /// it.
    pub repair_threads: usize,
    /// The repairs of one map change share their local searches and post-optimized stretches
    /// ([`common::memo::RepairMemo`]); the updates are the same either way.
    pub share_repairs: bool,
}

/// A path the planner holds for a UAV.
#[derive(Debug, Clone)]
pub struct HeldPath {
    pub revision: u64,
    pub map_epoch: u64,
    pub map_version: u64,
    pub goal: Goal,
    pub goal_cell: Cell,
    pub options: RequestOptions,
    pub path: PlannedPath,
    /// No path existed at the last change: the UAV was told to hold at `path.start`, and
    /// every later map change retries.
    pub holding: bool,
}

#[derive(Debug)]
struct Uav {
    held: Option<HeldPath>,
    state: Option<(UavState, f64)>,
    encoding: WireEncoding,
    alive: bool,
    gone_since_s: Option<f64>,
    /// The UAV's D* Lite search (that method only, from its first repair on): the one repair
    /// state that lives between map changes.
    dstar: Option<DStarLite>,
}

/// Why a UAV could not be added.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the planner already tracks {0} UAVs (max_uavs)")]
pub struct FleetFull(pub usize);

/// The fleet.
#[derive(Debug)]
pub struct Fleet {
    cfg: FleetConfig,
    uavs: BTreeMap<UavId, Uav>,
    next_revision: u64,
    /// One per repair thread, created at the first map change that needs it.
    workspaces: Vec<RepairWorkspace>,
    /// What the last map change's repairs shared ([`Fleet::last_shared`]).
    last_shared: Option<MemoStats>,
}

/// One UAV's part of a map change, prepared under `&mut Fleet` and run on any repair thread.
struct Job<'a> {
    id: &'a UavId,
    held: &'a HeldPath,
    state: Option<&'a (UavState, f64)>,
    encoding: WireEncoding,
    /// Taken out of the UAV for the map change (only one thread ever locks it).
    dstar: Mutex<Option<DStarLite>>,
}

/// The work of a map change for one UAV (in a thread's workspace, with the UAV's D* Lite
/// search), as `attempt` asks.
type JobFn<'a> = dyn Fn(&mut RepairWorkspace, &Job<'_>, &mut Option<DStarLite>, Attempt) -> Option<NewRevision>
    + Sync
    + 'a;

/// Which try at one UAV's part of a map change [`Fleet::run_change`] asks for. A repair that
/// panics must not leave the UAV on its old path, which may now cross new no-fly cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Attempt {
    /// The change's own work: the configured repair (a full replan for a holding UAV and on
    /// a new map).
    First,
    /// `First` panicked: a full riskA* replan from the predicted pose, on a fresh workspace.
    Full,
    /// `Full` panicked too: what a UAV without a path does (hold at the predicted pose).
    Hold,
}

/// What a repair asks to publish: the path of the UAV's next revision.
#[derive(Debug)]
struct NewRevision {
    path: PlannedPath,
    reason: PathReason,
    /// The path is "hold here" (no path to the goal).
    holding: bool,
    /// The goal's cell on the map of this change, when it is another one (a new map).
    goal_cell: Option<Cell>,
}

impl Fleet {
    /// `revision_base`: revisions start above it (the service uses its start time, so that a
    /// restarted planner never reuses a revision a UAV has already seen).
    pub fn new(cfg: FleetConfig, revision_base: u64) -> Self {
        Self {
            cfg,
            uavs: BTreeMap::new(),
            next_revision: revision_base + 1,
            workspaces: Vec::new(),
            last_shared: None,
        }
    }

    /// How much the repairs of the last map change shared through its memo (`None` before
    /// the first change, or with [`FleetConfig::share_repairs`] off).
    pub fn last_shared(&self) -> Option<MemoStats> {
        self.last_shared
    }

    pub fn len(&self) -> usize {
        self.uavs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.uavs.is_empty()
    }
    pub fn contains(&self, id: &UavId) -> bool {
        self.uavs.contains_key(id)
    }
    pub fn held(&self, id: &UavId) -> Option<&HeldPath> {
        self.uavs.get(id).and_then(|u| u.held.as_ref())
    }
    pub fn encoding_of(&self, id: &UavId) -> WireEncoding {
        self.uavs
            .get(id)
            .map_or(WireEncoding::Bincode, |u| u.encoding)
    }
    pub fn last_state(&self, id: &UavId) -> Option<&UavState> {
        self.uavs
            .get(id)
            .and_then(|u| u.state.as_ref().map(|s| &s.0))
    }

    /// The repair workspaces created so far (at most one per repair thread) and the bytes
    /// their arrays hold; the per-UAV D* Lite searches are not included.
    pub fn workspace_memory(&self) -> (usize, usize) {
        (
            self.workspaces.len(),
            self.workspaces
                .iter()
                .map(RepairWorkspace::memory_bytes)
                .sum(),
        )
    }

    fn entry(&mut self, id: &UavId) -> Result<&mut Uav, FleetFull> {
        if !self.uavs.contains_key(id) {
            if self.uavs.len() >= self.cfg.max_uavs {
                return Err(FleetFull(self.uavs.len()));
            }
            self.uavs.insert(
                id.clone(),
                Uav {
                    held: None,
                    state: None,
                    encoding: WireEncoding::Bincode,
                    alive: false,
                    gone_since_s: None,
                    dstar: None,
                },
            );
        }
        Ok(self.uavs.get_mut(id).expect("inserted above"))
    }

    /// Makes every later revision greater than `rev`: a planner that takes a UAV over from
    /// another planner continues above that planner's last revision (UAVs accept only newer
    /// ones, and the other planner may have started later, with a higher base).
    pub fn revisions_above(&mut self, rev: u64) {
        self.next_revision = self.next_revision.max(rev.saturating_add(1));
    }

    fn take_revision(&mut self) -> u64 {
        let r = self.next_revision;
        self.next_revision += 1;
        r
    }

    /// Holds a new path for `id` (answer to a plan request) and returns the update to put on
    /// its path key. Path updates for this UAV then use `encoding`.
    #[allow(clippy::too_many_arguments)]
    pub fn hold(
        &mut self,
        id: &UavId,
        map: &VersionedMap,
        goal: Goal,
        goal_cell: Cell,
        options: RequestOptions,
        path: PlannedPath,
        encoding: WireEncoding,
    ) -> Result<PathUpdate, FleetFull> {
        let revision = self.take_revision();
        let u = self.entry(id)?;
        u.encoding = encoding;
        // A new goal: the UAV's D* Lite search belongs to the old one.
        u.dstar = None;
        u.held = Some(HeldPath {
            revision,
            map_epoch: map.epoch,
            map_version: map.version,
            goal,
            goal_cell,
            options,
            path: path.clone(),
            holding: false,
        });
        Ok(PathUpdate {
            uav_id: id.clone(),
            revision,
            map_epoch: map.epoch,
            map_version: map.version,
            reason: PathReason::Planned,
            path,
        })
    }

    /// Records a reported state (reordered or stale ones are dropped). Returns whether it
    /// was kept. A state with a non-finite pose, speed or progress is dropped too: bincode
    /// carries NaN, and repairs would start from it.
    pub fn on_state(&mut self, state: UavState, now_s: f64) -> bool {
        let p = &state.pose;
        if ![
            p.x_m,
            p.y_m,
            p.heading_rad,
            state.speed_mps,
            state.progress_m,
        ]
        .iter()
        .all(|v| v.is_finite())
        {
            tracing::warn!(uav = %state.uav_id, "state with a non-finite number dropped");
            return false;
        }
        let id = state.uav_id.clone();
        let Ok(u) = self.entry(&id) else {
            return false;
        };
        if let Some((old, at)) = &u.state
            && state.seq <= old.seq
            && now_s - at < 5.0
        {
            return false;
        }
        u.state = Some((state, now_s));
        true
    }

    /// The UAV's liveliness token appeared.
    pub fn on_alive(&mut self, id: &UavId) {
        if let Ok(u) = self.entry(id) {
            u.alive = true;
            u.gone_since_s = None;
        }
    }

    /// The UAV's liveliness token is gone.
    pub fn on_gone(&mut self, id: &UavId, now_s: f64) {
        if let Some(u) = self.uavs.get_mut(id) {
            u.alive = false;
            u.gone_since_s.get_or_insert(now_s);
        }
    }

    /// Forgets UAVs whose token has been gone longer than the grace period.
    pub fn expire(&mut self, now_s: f64) -> Vec<UavId> {
        let grace = self.cfg.uav_grace_s;
        let gone: Vec<UavId> = self
            .uavs
            .iter()
            .filter(|(_, u)| u.gone_since_s.is_some_and(|t| now_s - t >= grace))
            .map(|(id, _)| id.clone())
            .collect();
        for id in &gone {
            self.uavs.remove(id);
        }
        gone
    }

    /// Forgets one UAV at once (e.g. handed to another planner).
    pub fn forget(&mut self, id: &UavId) -> bool {
        self.uavs.remove(id).is_some()
    }

    /// Checks every held path against `M_diff` of a map change and repairs the affected
    /// ones on `map` (the new map). Returns the updates to publish, one per repaired UAV.
    pub fn on_map_change(
        &mut self,
        map: &VersionedMap,
        diff: &DiffMap,
        clock: &dyn Clock,
    ) -> Vec<PathUpdate> {
        let mut out = Vec::new();
        self.on_map_change_with(map, diff, clock, &mut |u, _| out.push(u));
        out
    }

    /// [`Fleet::on_map_change`] handing each update (with the UAV's encoding) to `emit` as
    /// soon as it and those before it are done and handed over by their repair threads (in
    /// batches of up to 16, see `run_in_order`), while later UAVs are still being repaired.
    /// The repairs are shared by the repair threads; updates come in UAV id order and their
    /// revisions are those of a repair one UAV after the other.
    pub fn on_map_change_with(
        &mut self,
        map: &VersionedMap,
        diff: &DiffMap,
        clock: &dyn Clock,
        emit: &mut dyn FnMut(PathUpdate, WireEncoding),
    ) {
        let cfg = self.cfg;
        self.run_change(map, true, false, emit, &|ws, job, dstar, attempt| {
            map_change_one(&cfg, ws, dstar, map, diff, job, clock, attempt)
        });
    }

    /// After a map replacement of another size (new epoch): replans every held path from
    /// the predicted pose with a full search.
    pub fn on_new_map(&mut self, map: &VersionedMap, clock: &dyn Clock) -> Vec<PathUpdate> {
        let mut out = Vec::new();
        self.on_new_map_with(map, clock, &mut |u, _| out.push(u));
        out
    }

    /// [`Fleet::on_new_map`] handing each update to `emit` as soon as it is final (see
    /// [`Fleet::on_map_change_with`]).
    pub fn on_new_map_with(
        &mut self,
        map: &VersionedMap,
        clock: &dyn Clock,
        emit: &mut dyn FnMut(PathUpdate, WireEncoding),
    ) {
        let cfg = self.cfg;
        // The D* Lite searches were built on the old map.
        self.run_change(map, false, true, emit, &|ws, job, dstar, attempt| {
            new_map_one(&cfg, ws, dstar, map, job, clock, attempt)
        });
    }

    /// Runs `work` for every UAV holding a path (not the arrived ones when `skip_arrived`) on
    /// the repair threads, then publishes and applies the new revisions in UAV id order.
    /// When a UAV's work panics, it is run again as a full replan ([`Attempt::Full`]) on a
    /// fresh workspace, and when that panics too, as "hold" ([`Attempt::Hold`]).
    fn run_change(
        &mut self,
        map: &VersionedMap,
        skip_arrived: bool,
        reset_dstar: bool,
        emit: &mut dyn FnMut(PathUpdate, WireEncoding),
        work: &JobFn<'_>,
    ) {
        let threads = match self.cfg.repair_threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        };
        let mut next_revision = self.next_revision;
        // Built once here for every thread's checks, before the first repair's post-
        // optimization would run without it.
        map.grid.clearance_field();
        // Updates applied to the fleet after the last repair (the jobs borrow it until then).
        let mut applied: Vec<(usize, u64, NewRevision)> = Vec::new();
        let jobs: Vec<Job<'_>> = self
            .uavs
            .iter_mut()
            .filter_map(|(id, u)| {
                let Uav {
                    held,
                    state,
                    encoding,
                    dstar,
                    ..
                } = u;
                if reset_dstar {
                    *dstar = None;
                }
                let held = held.as_ref()?;
                if skip_arrived
                    && matches!(state.as_ref().map(|s| s.0.mode), Some(UavMode::Arrived))
                {
                    return None;
                }
                Some(Job {
                    id,
                    held,
                    state: state.as_ref(),
                    encoding: *encoding,
                    dstar: Mutex::new(dstar.take()),
                })
            })
            .collect();
        // One memo per change: its answers hold on this grid only.
        let memo = self
            .cfg
            .share_repairs
            .then(|| Arc::new(RepairMemo::new(&map.grid)));
        let run_one = |ws: &mut RepairWorkspace, job: &Job<'_>| {
            let mut dstar = job.dstar.lock().unwrap_or_else(|e| e.into_inner());
            let mut attempt = Attempt::First;
            loop {
                let e = match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    work(ws, job, &mut dstar, attempt)
                })) {
                    Ok(r) => return r,
                    Err(e) => e,
                };
                // The workspace may be half-way through a search, and so may the UAV's D* Lite
                // search: start afresh (D* Lite builds a new one at the next repair).
                *ws = RepairWorkspace::default();
                ws.ctx.borderland.share(memo.clone());
                *dstar = None;
                let e = panic_message(e.as_ref());
                attempt = match attempt {
                    Attempt::First => {
                        tracing::error!(uav = %job.id, "the repair panicked ({e}): replanning in full from the predicted pose");
                        Attempt::Full
                    }
                    Attempt::Full => {
                        tracing::error!(uav = %job.id, "the full replan after a panicked repair panicked too ({e}): holding");
                        Attempt::Hold
                    }
                    Attempt::Hold => {
                        tracing::error!(uav = %job.id, "computing where to hold panicked ({e}): no update");
                        return None;
                    }
                };
            }
        };
        let mut apply = |i: usize, r: Option<NewRevision>| {
            let Some(nr) = r else { return };
            let revision = next_revision;
            next_revision += 1;
            let job = &jobs[i];
            emit(
                PathUpdate {
                    uav_id: job.id.clone(),
                    revision,
                    map_epoch: map.epoch,
                    map_version: map.version,
                    reason: nr.reason,
                    path: nr.path.clone(),
                },
                job.encoding,
            );
            applied.push((i, revision, nr));
        };
        let threads = threads.min(jobs.len()).max(1);
        while self.workspaces.len() < threads {
            self.workspaces.push(RepairWorkspace::default());
        }
        for ws in &mut self.workspaces[..threads] {
            ws.ctx.borderland.share(memo.clone());
        }
        run_in_order(&mut self.workspaces[..threads], &jobs, &run_one, &mut apply);
        for ws in &mut self.workspaces[..threads] {
            ws.ctx.borderland.share(None);
        }
        self.last_shared = memo.as_ref().map(|m| m.stats());
        if let (Some(m), Some(s)) = (&memo, self.last_shared) {
            tracing::debug!(
                search_hits = s.search_hits,
                search_runs = s.search_runs,
                piece_hits = s.piece_hits,
                piece_runs = s.piece_runs,
                dubins_hits = s.dubins_hits,
                dubins_runs = s.dubins_runs,
                leg_hits = s.leg_hits,
                leg_runs = s.leg_runs,
                deviation_hits = s.deviation_hits,
                deviation_runs = s.deviation_runs,
                memo_bytes = m.memory_bytes(),
                "shared repair work of this change"
            );
        }
        self.next_revision = next_revision;
        // Give the D* Lite searches back and apply the new revisions.
        let mut applied = applied.into_iter().peekable();
        type Back = (UavId, Option<DStarLite>, Option<(u64, NewRevision)>);
        let back: Vec<Back> = jobs
            .into_iter()
            .enumerate()
            .filter_map(|(i, j)| {
                let dstar = j.dstar.into_inner().unwrap_or_else(|e| e.into_inner());
                let upd = applied
                    .next_if(|(k, _, _)| *k == i)
                    .map(|(_, r, nr)| (r, nr));
                (dstar.is_some() || upd.is_some()).then(|| (j.id.clone(), dstar, upd))
            })
            .collect();
        for (id, dstar, upd) in back {
            let Some(u) = self.uavs.get_mut(&id) else {
                continue;
            };
            u.dstar = dstar;
            if let (Some((revision, nr)), Some(h)) = (upd, u.held.as_mut()) {
                h.revision = revision;
                h.map_epoch = map.epoch;
                h.map_version = map.version;
                h.path = nr.path;
                h.holding = nr.holding;
                if let Some(gc) = nr.goal_cell {
                    h.goal_cell = gc;
                }
            }
        }
    }
}

/// Most results a repair thread hands over at once (see [`run_in_order`]).
const MAX_HANDOVER: usize = 16;

/// Runs `work` on every job, spread over one thread per workspace, and hands the results
/// to `apply` in job order, each as soon as it and all earlier ones are done and handed
/// over. One workspace runs everything on the calling thread.
///
/// A thread hands its results over in batches that double from one result to
/// [`MAX_HANDOVER`]: the first updates go out at once, and later each hand-over (which may
/// wake the calling thread, and through `apply` the publisher, on a core the other repair
/// threads are using) is paid once per batch instead of once per UAV. The results and their
/// order do not depend on it.
fn run_in_order<J: Sync, R: Send>(
    workspaces: &mut [RepairWorkspace],
    jobs: &[J],
    work: &(dyn Fn(&mut RepairWorkspace, &J) -> R + Sync),
    apply: &mut dyn FnMut(usize, R),
) {
    if let [ws] = workspaces {
        for (i, j) in jobs.iter().enumerate() {
            apply(i, work(ws, j));
        }
        return;
    }
    let next = AtomicUsize::new(0);
    let (tx, rx) = std::sync::mpsc::channel::<Vec<(usize, R)>>();
    std::thread::scope(|s| {
        for ws in workspaces.iter_mut() {
            let (tx, next) = (tx.clone(), &next);
            let spawned = std::thread::Builder::new()
                .name("fleet-repair".into())
                .spawn_scoped(s, move || {
                    let mut batch = Vec::new();
                    let mut size = 1;
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(j) = jobs.get(i) else { break };
                        batch.push((i, work(ws, j)));
                        if batch.len() >= size {
                            size = (2 * size).min(MAX_HANDOVER);
                            let full = std::mem::replace(&mut batch, Vec::with_capacity(size));
                            if tx.send(full).is_err() {
                                return;
                            }
                        }
                    }
                    if !batch.is_empty() {
                        let _ = tx.send(batch);
                    }
                });
            if let Err(e) = spawned {
                // The threads already running (or this one, below) take its share.
                tracing::warn!("could not start a repair thread: {e}");
            }
        }
        drop(tx);
        let mut done: Vec<Option<R>> = std::iter::repeat_with(|| None).take(jobs.len()).collect();
        let mut next_apply = 0;
        for batch in rx.iter() {
            for (i, r) in batch {
                done[i] = Some(r);
            }
            while let Some(r) = done.get_mut(next_apply).and_then(Option::take) {
                apply(next_apply, r);
                next_apply += 1;
            }
        }
        // Jobs no thread took (none could start), or whose results a thread still held when
        // it panicked (`work` catches a repair's panics, so only a panic outside a repair
        // gets here; the scope then panics anyway): run them here, in order.
        if next_apply < jobs.len() {
            let mut ws = RepairWorkspace::default();
            for (i, j) in jobs.iter().enumerate().skip(next_apply) {
                let r = done[i].take().unwrap_or_else(|| work(&mut ws, j));
                apply(i, r);
            }
        }
    });
}

/// Where the UAV will be when it acts on an update sent now.
fn predicted(
    cfg: &FleetConfig,
    state: Option<&(UavState, f64)>,
    held: &HeldPath,
    now_s: f64,
) -> planning::Predicted {
    let (reported, advance) = match state {
        Some((s, at)) if s.mode != UavMode::Idle || s.path_revision != 0 => {
            let age = (now_s - at).clamp(0.0, cfg.max_state_age_s);
            let speed = if s.speed_mps.is_finite() {
                s.speed_mps.max(0.0)
            } else {
                0.0
            };
            (s.pose, speed * (cfg.prediction_latency_s + age))
        }
        // No report yet: the UAV is where its path starts.
        _ => (held.path.start, 0.0),
    };
    planning::predict(&held.path, reported, advance)
}

/// One UAV's part of a map change: a holding UAV retries with a full search; a flying one is
/// repaired when the change touches what is left of its path, with the configured method or,
/// for [`Attempt::Full`], a full riskA* replan (as the riskA* method and a fallback do).
#[allow(clippy::too_many_arguments)]
fn map_change_one(
    cfg: &FleetConfig,
    ws: &mut RepairWorkspace,
    dstar: &mut Option<DStarLite>,
    map: &VersionedMap,
    diff: &DiffMap,
    job: &Job<'_>,
    clock: &dyn Clock,
    attempt: Attempt,
) -> Option<NewRevision> {
    let held = job.held;
    if attempt == Attempt::Hold {
        // As when no path exists (`Repair::run`): a holding UAV goes on holding.
        if held.holding {
            return None;
        }
        let pred = predicted(cfg, job.state, held, clock.now_s());
        return Some(no_path(map, &pred, None));
    }
    if held.holding {
        // Any change (a lifted no-fly zone too) may have opened a way.
        let here = job.state.map_or(held.path.start, |s| s.0.pose);
        let pred = planning::Predicted {
            pose: here,
            seg: 0,
            finished: false,
            traj_s_m: 0.0,
        };
        let remaining = [Point::new(here.x_m, here.y_m)];
        let r = Repair {
            cfg,
            map,
            diff,
            held,
            id: job.id,
            clock,
        };
        return r.run(
            ws,
            dstar,
            Engine::Full,
            held.goal_cell,
            &pred,
            &remaining,
            None,
        );
    }
    if diff.is_empty() {
        return None;
    }
    let pred = predicted(cfg, job.state, held, clock.now_s());
    if pred.finished {
        return None;
    }
    let remaining = planning::remaining_points(&held.path, &pred);
    if !planning::touches_diff(
        &map.grid,
        diff,
        &remaining,
        held.path.trajectory.as_ref(),
        pred.traj_s_m,
    ) {
        return None;
    }
    let r = Repair {
        cfg,
        map,
        diff,
        held,
        id: job.id,
        clock,
    };
    let engine = match attempt {
        Attempt::First => Engine::Configured,
        Attempt::Full | Attempt::Hold => Engine::Full,
    };
    r.run(ws, dstar, engine, held.goal_cell, &pred, &remaining, None)
}

/// One UAV's part of a map replacement: a full search from the predicted pose (the same for
/// [`Attempt::First`] and [`Attempt::Full`]; the latter runs on a fresh workspace).
fn new_map_one(
    cfg: &FleetConfig,
    ws: &mut RepairWorkspace,
    dstar: &mut Option<DStarLite>,
    map: &VersionedMap,
    job: &Job<'_>,
    clock: &dyn Clock,
    attempt: Attempt,
) -> Option<NewRevision> {
    let held = job.held;
    let pred = predicted(cfg, job.state, held, clock.now_s());
    if pred.finished {
        return None;
    }
    if attempt == Attempt::Hold {
        // As when no path exists (`Repair::run`), with the goal's cell on this map.
        let gc = map.grid.cell_at(held.goal.point());
        return Some(no_path(map, &pred, gc.filter(|&gc| gc != held.goal_cell)));
    }
    let remaining = planning::remaining_points(&held.path, &pred);
    let no_diff = DiffMap::default();
    let r = Repair {
        cfg,
        map,
        diff: &no_diff,
        held,
        id: job.id,
        clock,
    };
    match map.grid.cell_at(held.goal.point()) {
        Some(gc) => r.run(
            ws,
            dstar,
            Engine::Full,
            gc,
            &pred,
            &remaining,
            Some(PathReason::Resynced),
        ),
        None => Some(no_path(map, &pred, None)),
    }
}

/// The context of one UAV's repair.
struct Repair<'a> {
    cfg: &'a FleetConfig,
    map: &'a VersionedMap,
    diff: &'a DiffMap,
    held: &'a HeldPath,
    id: &'a UavId,
    clock: &'a dyn Clock,
}

impl Repair<'_> {
    /// Repairs from `remaining[0]` (the predicted position) to the goal (in `goal_cell` on
    /// this map) and smooths the result; `None` when the old path stays. When the search
    /// fails (budget, deadline, bad input), the old path stays only if what is left of it is
    /// still clear on this map; else a failed configured repair is followed by a full riskA*
    /// replan, and a failed full replan by "hold" (as when no path exists).
    #[allow(clippy::too_many_arguments)]
    fn run(
        &self,
        ws: &mut RepairWorkspace,
        dstar: &mut Option<DStarLite>,
        engine: Engine,
        goal_cell: Cell,
        pred: &planning::Predicted,
        remaining: &[Point],
        reason_override: Option<PathReason>,
    ) -> Option<NewRevision> {
        let (cfg, held, id, clock) = (self.cfg, self.held, self.id, self.clock);
        let grid = &self.map.grid;
        let new_goal_cell = (goal_cell != held.goal_cell).then_some(goal_cell);
        let pos = remaining[0];
        if grid.cell_at(pos).is_none_or(|c| grid.is_no_fly(c)) {
            if held.holding {
                return None;
            }
            tracing::error!(uav = %id, "predicted position ({:.1}, {:.1}) m is no longer flyable: holding", pos.x_m, pos.y_m);
            return Some(no_path(self.map, pred, new_goal_cell));
        }
        let t0 = clock.now_s();
        let deadline = t0 + cfg.repair_timeout_s;
        let stop = || clock.now_s() > deadline;
        let budget = Budget {
            max_expansions: cfg.max_expansions,
            check_every: 1024,
            should_stop: Some(&stop),
        };
        let opts = PlanOptions {
            algorithm: held.options.algorithm,
            k: held.options.k,
            ..PlanOptions::default()
        };
        let goal_p = held.goal.point();
        let res = run_repair(
            engine,
            cfg.repair,
            ws,
            dstar,
            grid,
            self.diff,
            remaining,
            goal_cell,
            goal_p,
            &opts,
            held.options.post_opt,
            &budget,
        );
        let (poly, cells, expanded, reason, splice) = match res {
            RepairResult::Unchanged => {
                // The polyline still stands, but the curve strays from it and may now touch
                // or come too close to a new no-fly cell: then smooth the same polyline again.
                let t = held.path.trajectory.as_ref()?;
                if planning::held_curve_keeps_room(grid, t, pred.traj_s_m) {
                    return None;
                }
                let poly = Polyline::new(grid, remaining.to_vec())?;
                let cells = common::los::polyline_cells(grid, &poly.points);
                tracing::warn!(uav = %id, "the curve ahead touches or nears the change, its polyline does not: smoothing it again");
                (poly, cells, 0, unchanged_reason(cfg.repair), false)
            }
            RepairResult::NoSolution if held.holding => return None,
            RepairResult::NoSolution => {
                tracing::warn!(uav = %id, "no path from the predicted pose to the goal on the new map: holding");
                return Some(no_path(self.map, pred, new_goal_cell));
            }
            RepairResult::Failed(e) if held.holding => {
                // Its path is "hold here": it goes on holding and retries at the next change.
                tracing::warn!(uav = %id, "the full replan of a holding UAV failed, it goes on holding: {e}");
                return None;
            }
            RepairResult::Failed(e) => {
                // The search gave up (budget, deadline, bad input): it says nothing about the
                // old path, which may now cross the new no-fly cells.
                if self.held_path_stays_clear(pred, remaining) {
                    tracing::warn!(uav = %id, "the {} failed ({e}); what is left of the held path is still clear on the new map: it is kept", engine.what());
                    return None;
                }
                if engine == Engine::Configured {
                    tracing::warn!(uav = %id, "the repair failed ({e}) and what is left of the held path is not clear on the new map: replanning in full from the predicted pose");
                    // The full replan's own failure comes back here with `Engine::Full`
                    // (the check above gives the same answer: same map, same held path).
                    return self.run(
                        ws,
                        dstar,
                        Engine::Full,
                        goal_cell,
                        pred,
                        remaining,
                        reason_override,
                    );
                }
                tracing::error!(uav = %id, "the full replan failed ({e}) and what is left of the held path is not clear on the new map: holding at the predicted pose");
                return Some(no_path(self.map, pred, new_goal_cell));
            }
            RepairResult::NewPath {
                poly,
                cells,
                expanded,
                reason,
            } => (
                poly,
                cells,
                expanded,
                reason,
                engine == Engine::Configured && !held.holding,
            ),
        };
        let reason = reason_override.unwrap_or(reason);
        let radius = held
            .options
            .turn_radius_m
            .unwrap_or(cfg.smooth.default_turn_radius_m);
        // The map change's memo, when the fleet shares work between its repairs.
        let memo = ws.ctx.borderland.shared().cloned();
        let memo = memo.as_deref();
        let traj = if splice {
            // Keep the old curve outside the repaired stretch (checked again on this map).
            planning::resmooth_shared(
                grid,
                &held.path,
                pred,
                &poly.points,
                radius,
                cfg.smooth.min_turn_radius_m,
                held.goal.heading_rad,
                memo,
                Some(self.diff),
            )
        } else {
            planning::smooth_shared(
                grid,
                &poly.points,
                radius,
                cfg.smooth.min_turn_radius_m,
                pred.pose.heading_rad,
                held.goal.heading_rad,
                memo,
            )
        };
        let ms = (clock.now_s() - t0) * 1000.0;
        let path = planning::planned_path(grid, cells, poly, traj, pred.pose, expanded, ms);
        Some(NewRevision {
            path,
            reason,
            holding: false,
            goal_cell: new_goal_cell,
        })
    }

    /// Whether the UAV may go on flying what is left of its held path on this map: the
    /// polyline from the predicted position (`remaining`) stays on the map and touches no
    /// no-fly cell, and the curve ahead, when there is one, keeps the room a held curve must
    /// keep ([`planning::held_curve_keeps_room`]).
    fn held_path_stays_clear(&self, pred: &planning::Predicted, remaining: &[Point]) -> bool {
        let grid = &self.map.grid;
        planning::path_is_clear(grid, remaining)
            && self
                .held
                .path
                .trajectory
                .as_ref()
                .is_none_or(|t| planning::held_curve_keeps_room(grid, t, pred.traj_s_m))
    }
}

/// The reason of an update that only re-smooths a path the configured method left as it was.
fn unchanged_reason(kind: RepairKind) -> PathReason {
    match kind {
        RepairKind::Borderland => PathReason::RepairedBorderland,
        RepairKind::Dstarlite => PathReason::RepairedDstarLite,
        RepairKind::Riskastar => PathReason::RepairedFull,
    }
}

/// The text of a caught panic.
fn panic_message(payload: &(dyn std::any::Any + Send)) -> &str {
    payload
        .downcast_ref::<&str>()
        .copied()
        .or_else(|| payload.downcast_ref::<String>().map(String::as_str))
        .unwrap_or("no message")
}

/// "Hold position": a path of one point, the predicted position. Goal and options are kept
/// so that every later map change tries again.
fn no_path(map: &VersionedMap, pred: &planning::Predicted, goal_cell: Option<Cell>) -> NewRevision {
    let p = Point::new(pred.pose.x_m, pred.pose.y_m);
    let cells: Vec<Cell> = map.grid.cell_at(p).into_iter().collect();
    let poly = Polyline {
        points: vec![p],
        cost: 0.0,
        length_m: 0.0,
    };
    NewRevision {
        path: planning::planned_path(&map.grid, cells, poly, None, pred.pose, 0, 0.0),
        reason: PathReason::NoPath,
        holding: true,
        goal_cell,
    }
}

/// A pose helper for tests and callers.
pub fn pose(x_m: f64, y_m: f64, heading_rad: f64) -> Pose {
    Pose {
        x_m,
        y_m,
        heading_rad,
    }
}

#[cfg(test)]
#[path = "fleet_tests.rs"]
mod tests;
