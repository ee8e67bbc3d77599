//! Grid search: riskA* (paper Alg. 1, Eq. 5-11) and the two baselines of Tables 2-3, A* and
//! RA*, over one engine.
//!
//! Move rules (all algorithms): 8-connected; no-fly cells are closed (Alg. 1 line 3); a
//! diagonal move is allowed only when both side cells are flyable (no corner cutting, the
//! rule the Moving AI optimal lengths assume and the one our line-of-sight check enforces).
//! Among open nodes of equal `f` the one with the lower risk-cost is expanded first (Alg. 1
//! lines 6-7), then the lower cell index, so every run is reproducible.
//!
//! # Why riskA* with `k <= 1` is optimal (and why closed cells are never reopened)
//! With `c(a, b) = (r_a + r_b) / 2 * d(a, b)` (Eq. 9), `d_min` the cell size, `r_min` the
//! map's smallest flyable risk-cost and `D(x)` the Euclidean distance to the goal, Eq. 11 is
//! `h(x) = (r_x + r_goal) / 2 * d_min + (D(x) - d_min) * r_min` and `h(goal) = 0`.
//! - *Consistent*: for a move `a -> b` (`d = d(a, b) >= d_min`, `D(a) - D(b) <= d`),
//!   `h(a) - h(b) <= (r_a - r_b) / 2 * d_min + d * r_min`, and
//!   `c(a, b) - that >= (r_b - r_min) d_min + (d - d_min)((r_a + r_b) / 2 - r_min) >= 0`;
//!   into the goal, `h(a) <= (r_a + r_goal) / 2 * d = c(a, goal)` because every risk-cost is
//!   `>= r_min`. A consistent heuristic is admissible, and so is `k h` for `k <= 1` (since
//!   `k h(a) <= k c + k h(b) <= c + k h(b)`).
//! - Hence `f` never decreases along a path, the first time a cell is closed its `g` is
//!   optimal, and Alg. 1's rule of never reopening closed cells loses nothing: with
//!   `k <= 1` riskA* returns a minimum-cost path (equal in cost to Dijkstra, `k = 0`).
//!   `k > 1` is allowed (faster, not optimal), as in the paper's Table 1.
//! - `r_min` is [`RiskGrid::min_flyable_risk`]: a lower bound on every cell a path can use,
//!   also inside a [`Region`], so the argument holds for windowed searches too.
//!
//! A* (length, Euclidean `k D`) and RA* (length plus a risk term, same heuristic) are
//! consistent for `k <= 1` for the same reason: every move costs at least its length.
//!
//! # Engine
//! Per-cell state (`g`, parent, stamp) is one packed 16-byte record with generation stamps,
//! so a [`Searcher`] reused across queries allocates nothing and clears nothing per query:
//! its cost is what the search touches, not the map size (Borderland runs many small
//! windowed searches on big maps). The open set is a bucket queue over `f` with an exact
//! order inside the current bucket (`BucketQueue`), identical in its pops to a binary heap
//! with the Alg. 1 order, checked by tests. An interior cell tests its eight moves without
//! branches and then applies only the improving ones, in the same order. Work is bounded by
//! a caller-supplied [`Budget`] (expansions and a stop check), because `common` never reads
//! the clock.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use serde::{Deserialize, Serialize};

use crate::grid::{Cell, GridError, NO_FLY, RiskGrid};
use crate::landmarks::{self, Landmarks};
use crate::path::GridPath;

const SQRT2: f64 = std::f64::consts::SQRT_2;

/// Which planner to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Algorithm {
    /// riskA* (paper Alg. 1): motion cost = integral of risk (Eq. 8-9), f = g + k h (Eq. 11).
    #[default]
    RiskAStar,
    /// A* over path length only (Table 2-3 baseline), Euclidean heuristic.
    AStar,
    /// RA* of Guglieri, Lombardi & Ristorto, "Operation oriented path planning strategies
    /// for RPAS", Am. J. Sci. Tech. 2(6):321-328, 2015 (the paper's reference 12).
    ///
    /// Formula used here: moving from cell `a` onto cell `b` costs
    /// `dist(a, b) + w * r_c(b) * cell_size` with `w` = [`PlanOptions::ra_weight`] (default
    /// 1), and the heuristic is `k * dist(x, goal)` (Euclidean, admissible and consistent
    /// because every move costs at least its length). The reported `cost` of the result is,
    /// as for every algorithm, the Eq. 8-9 risk integral, so the three planners compare on
    /// one scale.
    ///
    /// Where it comes from: the paper (Sec. 6) says only that RA* "takes into account the
    /// risk-cost as an additive factor" in A*'s cost function, where A* optimizes length. The
    /// primary source could not be read here: its abstract (the only part we could retrieve)
    /// says the graph-search cost function incorporates the ENAC risk-analysis model, but
    /// gives no formula. So we take the literal reading: A*'s length cost plus the risk-cost
    /// of each cell entered, scaled by the cell size so both terms are in metres. The risk is
    /// charged per cell entered, not integrated per metre; that is what separates RA* from
    /// riskA*. On the built-in city it reproduces the paper's qualitative finding (Table 3:
    /// RA* paths shorter than riskA*'s, with a higher average risk-cost); see
    /// `docs/benchmarks.md`.
    RaStar,
}

impl std::str::FromStr for Algorithm {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "riskastar" | "riska*" | "risk-astar" => Ok(Self::RiskAStar),
            "astar" | "a*" => Ok(Self::AStar),
            "rastar" | "ra*" => Ok(Self::RaStar),
            other => Err(format!(
                "unknown algorithm {other:?}: expected riskastar, astar or rastar"
            )),
        }
    }
}

impl std::fmt::Display for Algorithm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::RiskAStar => "riskastar",
            Self::AStar => "astar",
            Self::RaStar => "rastar",
        })
    }
}

/// Options of one search.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanOptions {
    pub algorithm: Algorithm,
    /// The heuristic's adjustment variable `k` of Eq. 5 (riskA* and, as a weight, A* / RA*).
    /// `k = 0` is Dijkstra; `k <= 1` is optimal; the paper picks 0.75.
    pub k: f64,
    /// RA* risk weight `w`: moving onto cell `b` costs `dist(a, b) + w * r_c(b) * cell_size`
    /// (see [`Algorithm::RaStar`]).
    pub ra_weight: f64,
}

impl Default for PlanOptions {
    fn default() -> Self {
        Self {
            algorithm: Algorithm::RiskAStar,
            k: 0.75,
            ra_weight: 1.0,
        }
    }
}

impl PlanOptions {
    pub fn riskastar(k: f64) -> Self {
        Self {
            k,
            ..Self::default()
        }
    }
    pub fn astar() -> Self {
        Self {
            algorithm: Algorithm::AStar,
            k: 1.0,
            ..Self::default()
        }
    }
    pub fn rastar() -> Self {
        Self {
            algorithm: Algorithm::RaStar,
            k: 1.0,
            ..Self::default()
        }
    }
}

/// Bounds on the work of a search. `should_stop` is polled every `check_every` expansions;
/// a service passes a closure that checks its deadline and cancellation flag.
pub struct Budget<'a> {
    pub max_expansions: u64,
    pub check_every: u32,
    pub should_stop: Option<&'a dyn Fn() -> bool>,
}

impl std::fmt::Debug for Budget<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Budget")
            .field("max_expansions", &self.max_expansions)
            .field("check_every", &self.check_every)
            .field("should_stop", &self.should_stop.is_some())
            .finish()
    }
}

impl Default for Budget<'_> {
    fn default() -> Self {
        Self::unlimited()
    }
}

impl<'a> Budget<'a> {
    pub fn unlimited() -> Self {
        Self {
            max_expansions: u64::MAX,
            check_every: 4096,
            should_stop: None,
        }
    }
    pub fn expansions(max: u64) -> Self {
        Self {
            max_expansions: max,
            ..Self::unlimited()
        }
    }
    pub fn with_stop(mut self, f: &'a dyn Fn() -> bool) -> Self {
        self.should_stop = Some(f);
        self
    }
}

/// Why a search returned no path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("start {0}")]
    StartOutside(GridError),
    #[error("goal {0}")]
    GoalOutside(GridError),
    #[error("start cell {0} is a no-fly cell")]
    StartInNoFly(Cell),
    #[error("goal cell {0} is a no-fly cell")]
    GoalInNoFly(Cell),
    #[error("no path from {start} to {goal} ({expanded} cells expanded)")]
    NoPath {
        start: Cell,
        goal: Cell,
        expanded: u64,
    },
    #[error("search budget of {expanded} expansions exhausted")]
    BudgetExhausted { expanded: u64 },
    #[error("search cancelled after {expanded} expansions")]
    Cancelled { expanded: u64 },
    #[error("invalid option: {0}")]
    BadOption(String),
    /// The per-cell search state (16 bytes a cell) could not be allocated: the map is too
    /// large for this machine's memory. A service keeps running and answers with this.
    #[error(
        "cannot allocate the search state of this {cells}-cell map ({bytes} bytes): not enough memory"
    )]
    OutOfMemory { cells: usize, bytes: usize },
}

/// The cells a search may use. Side cells of diagonal moves only need to be flyable.
pub trait Region {
    fn allows(&self, x: u32, y: u32) -> bool;
}

/// The whole map.
#[derive(Debug, Clone, Copy)]
pub struct Everywhere;
impl Region for Everywhere {
    #[inline]
    fn allows(&self, _: u32, _: u32) -> bool {
        true
    }
}

/// An axis-aligned window of cells, inclusive bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
}
impl Region for Window {
    #[inline]
    fn allows(&self, x: u32, y: u32) -> bool {
        x >= self.x0 && x <= self.x1 && y >= self.y0 && y <= self.y1
    }
}

/// A region given by a closure.
pub struct FnRegion<F: Fn(u32, u32) -> bool>(pub F);
impl<F: Fn(u32, u32) -> bool> Region for FnRegion<F> {
    #[inline]
    fn allows(&self, x: u32, y: u32) -> bool {
        (self.0)(x, y)
    }
}
impl<F: Fn(u32, u32) -> bool> std::fmt::Debug for FnRegion<F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("FnRegion")
    }
}

/// An open-set entry: the node's `f`, its risk-cost (the Alg. 1 tie-break) and its index,
/// stored as the one integer key of the Alg. 1 order (see [`OpenEntry::new`]), so that the
/// queue compares entries without assembling keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct OpenEntry {
    /// `f` bits (high 64), risk-cost bits (next 32), cell index (low 32).
    key: u128,
}

impl OpenEntry {
    /// The Alg. 1 order as one integer key: smaller `f` first; among equal `f` the lower
    /// risk-cost first (lines 6-7); then the lower index, so that the order is total and runs
    /// are reproducible. `f` and `r` are never negative, and for non-negative floats the
    /// IEEE-754 bit patterns order like the values (the same order as `total_cmp`).
    #[inline(always)]
    fn new(f: f64, r: f32, idx: u32) -> Self {
        Self {
            key: ((f.to_bits() as u128) << 64) | ((r.to_bits() as u128) << 32) | idx as u128,
        }
    }
    #[inline(always)]
    fn f(&self) -> f64 {
        f64::from_bits((self.key >> 64) as u64)
    }
    #[cfg(test)]
    fn r(&self) -> f32 {
        f32::from_bits((self.key >> 32) as u32)
    }
    #[inline(always)]
    fn idx(&self) -> u32 {
        self.key as u32
    }
    #[inline(always)]
    fn rank(&self) -> u128 {
        self.key
    }
}

impl PartialOrd for OpenEntry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for OpenEntry {
    /// The Alg. 1 order, reversed because `BinaryHeap` is a max-heap: smaller `f` first;
    /// among equal `f` the lower risk-cost first (lines 6-7); then the lower index, so that
    /// the order is total and runs are reproducible.
    fn cmp(&self, o: &Self) -> Ordering {
        o.key.cmp(&self.key)
    }
}

/// The open set `O` of Alg. 1. Both implementations pop in exactly the same order
/// (`OpenEntry` (Alg. 1)), so the choice changes speed, never the result.
trait OpenSet {
    fn push(&mut self, e: OpenEntry);
    /// The best entry. `is_closed(idx)` tells entries of closed cells, which the caller skips
    /// anyway (lazy deletion): a queue may drop them unseen, which changes nothing else.
    fn pop(&mut self, is_closed: impl Fn(u32) -> bool) -> Option<OpenEntry>;
}

#[cfg(test)]
impl OpenSet for BinaryHeap<OpenEntry> {
    #[inline]
    fn push(&mut self, e: OpenEntry) {
        BinaryHeap::push(self, e);
    }
    #[inline]
    fn pop(&mut self, _: impl Fn(u32) -> bool) -> Option<OpenEntry> {
        BinaryHeap::pop(self)
    }
}

/// A bucket queue over `f` with an exact order inside the current bucket (a float version of
/// Dial's algorithm). Entries go into buckets of width `delta` by `floor(f / delta)`. The
/// current bucket, and every entry pushed at or below it, lives in `now`, kept sorted in the
/// full `OpenEntry` order (Alg. 1: `f`, then risk-cost, then index). All entries in `now` have
/// a smaller `f` than every bucketed entry, so `pop` returns the exact minimum whatever the
/// keys are; the buckets only make it cheap.
///
/// Buckets are a ring of `RING` vectors covering a window of `f` values; an entry beyond the
/// window (only possible when `delta` underestimates the spread of `f` in the open set) waits
/// in an overflow heap and joins when the current bucket reaches it.
#[derive(Debug)]
struct BucketQueue {
    inv_delta: f64,
    /// Absolute index of the current bucket (`floor(f / delta)`).
    cur: u64,
    started: bool,
    /// The current bucket, sorted so that the best entry is last.
    now: Vec<OpenEntry>,
    ring: Vec<Vec<OpenEntry>>,
    /// Entries in the ring.
    in_ring: usize,
    far: BinaryHeap<OpenEntry>,
}

/// Number of buckets in the ring; the bucket width is the spread bound over `RING / 2`. 512,
/// as in D* Lite's queue (`docs/benchmarks.md`, step 10): fewer, fuller buckets and a ring that
/// stays in L1.
const RING: usize = 512;

impl Default for BucketQueue {
    fn default() -> Self {
        Self {
            inv_delta: 1.0,
            cur: 0,
            started: false,
            now: Vec::new(),
            ring: (0..RING).map(|_| Vec::new()).collect(),
            in_ring: 0,
            far: BinaryHeap::new(),
        }
    }
}

impl BucketQueue {
    /// Empties the queue and sets the bucket width for a search whose successors' `f` lie
    /// within `spread` above the popped `f` (any positive value is correct; a good bound
    /// is fast).
    fn reset(&mut self, spread: f64) {
        self.now.clear();
        self.far.clear();
        // Entries left in the ring all sit in the buckets after `cur`: clear those only, so
        // that a small search (a Borderland window) pays for what it used, not for the ring.
        let mut b = self.cur;
        while self.in_ring > 0 {
            b += 1;
            let slot = &mut self.ring[(b % RING as u64) as usize];
            self.in_ring -= slot.len();
            slot.clear();
        }
        self.started = false;
        self.cur = 0;
        let delta = spread / (RING / 2) as f64;
        self.inv_delta = if delta.is_finite() && delta > 0.0 {
            1.0 / delta
        } else {
            1.0
        };
    }

    #[inline]
    fn bucket(&self, f: f64) -> u64 {
        // Saturating float-to-int conversion (monotone, which is all the queue needs); `f` is
        // never negative. Through `i64`: one instruction and a clamp, where `u64` needs a
        // branchy sequence on x86-64.
        (f * self.inv_delta) as i64 as u64
    }

    fn capacity(&self) -> usize {
        self.now.capacity()
            + self.far.capacity()
            + self.ring.iter().map(Vec::capacity).sum::<usize>()
    }

    /// Inserts into `now`, keeping it sorted best-last.
    #[inline]
    fn insert_now(&mut self, e: OpenEntry) {
        let k = e.rank();
        let pos = self.now.partition_point(|x| x.rank() > k);
        self.now.insert(pos, e);
    }

    /// Moves `cur` to the next bucket holding entries and makes it `now`. Called with `now`
    /// empty; false when the queue is empty.
    ///
    /// Entries of closed cells are dropped before the sort: they would be popped and skipped
    /// (about 30 % of riskA*'s pushes are such duplicates of a cell reached again with a
    /// better `g` and closed since), and the sort is the queue's largest cost.
    #[cold]
    fn advance(&mut self, is_closed: impl Fn(u32) -> bool) -> bool {
        loop {
            if self.in_ring == 0 {
                // Only overflow entries are left (or nothing): jump to the first of them.
                match self.far.peek() {
                    None => return false,
                    Some(e) => self.cur = self.bucket(e.f()),
                }
            } else {
                self.cur += 1;
            }
            let slot = (self.cur % RING as u64) as usize;
            if !self.ring[slot].is_empty() {
                // `now` is empty: swap the vectors instead of copying entries.
                std::mem::swap(&mut self.now, &mut self.ring[slot]);
                self.in_ring -= self.now.len();
            }
            while self
                .far
                .peek()
                .is_some_and(|e| self.bucket(e.f()) <= self.cur)
            {
                if let Some(e) = self.far.pop() {
                    self.now.push(e);
                }
            }
            self.now.retain(|e| !is_closed(e.idx()));
            if !self.now.is_empty() {
                self.now
                    .sort_unstable_by_key(|e| std::cmp::Reverse(e.rank()));
                return true;
            }
        }
    }
}

impl OpenSet for BucketQueue {
    #[inline(always)]
    fn push(&mut self, e: OpenEntry) {
        let b = self.bucket(e.f());
        if !self.started {
            self.started = true;
            self.cur = b;
        }
        if b <= self.cur {
            self.insert_now(e);
        } else if b - self.cur < RING as u64 {
            self.ring[(b % RING as u64) as usize].push(e);
            self.in_ring += 1;
        } else {
            self.far.push(e);
        }
    }

    #[inline]
    fn pop(&mut self, is_closed: impl Fn(u32) -> bool) -> Option<OpenEntry> {
        if self.now.is_empty() && !self.advance(is_closed) {
            return None;
        }
        self.now.pop()
    }
}

/// Search state of one cell, packed so that touching a neighbour touches one place.
/// `stamp` is `2 * generation` when the cell was reached in this search (open), `+ 1` when
/// it is closed (and then `g` is `-inf`, the goal's excepted); anything else means "not seen
/// in this search".
#[derive(Debug, Clone, Copy, Default)]
struct NodeState {
    g: f64,
    parent: u32,
    stamp: u32,
}

/// Reusable search state: per-cell arrays with generation stamps (so a query costs nothing
/// per cell of the map, only per cell it touches) and the open sets.
#[derive(Debug, Default)]
pub struct Searcher {
    nodes: Vec<NodeState>,
    generation: u32,
    queue: BucketQueue,
    last_goal_g: Option<f64>,
    /// Tests run the same search on a plain binary heap to check the bucket queue.
    #[cfg(test)]
    binary_heap: bool,
}

/// Plans with a fresh [`Searcher`] over the whole map.
pub fn plan(
    grid: &RiskGrid,
    start: Cell,
    goal: Cell,
    opts: &PlanOptions,
    budget: &Budget<'_>,
) -> Result<GridPath, PlanError> {
    Searcher::new().search(grid, start, goal, opts, &Everywhere, budget)
}

/// Checks that a cell is inside the map and flyable.
pub fn check_endpoints(grid: &RiskGrid, start: Cell, goal: Cell) -> Result<(), PlanError> {
    grid.check_cell(start.x as i64, start.y as i64)
        .map_err(PlanError::StartOutside)?;
    grid.check_cell(goal.x as i64, goal.y as i64)
        .map_err(PlanError::GoalOutside)?;
    if grid.is_no_fly(start) {
        return Err(PlanError::StartInNoFly(start));
    }
    if grid.is_no_fly(goal) {
        return Err(PlanError::GoalInNoFly(goal));
    }
    Ok(())
}

/// The riskA* heuristic of Eq. 11 (without `k`): `r_n` and `r_goal` are the risk-costs of the
/// node and the goal, `dist` the Euclidean distance between their centres, `dist_min` the
/// distance between orthogonal neighbours (the cell size) and `r_min` the map's smallest
/// flyable risk-cost. Zero at the goal (`dist == 0`).
#[inline]
pub fn risk_heuristic(r_n: f64, r_goal: f64, dist: f64, dist_min: f64, r_min: f64) -> f64 {
    if dist <= 0.0 {
        0.0
    } else {
        0.5 * (r_n + r_goal) * dist_min + (dist - dist_min).max(0.0) * r_min
    }
}

/// Euclidean distance in metres between the centres of two cells `(dx, dy)` cells apart.
/// Every heuristic of this module measures distance this way.
#[inline]
pub fn cell_distance(dx: i64, dy: i64, cell_size_m: f64) -> f64 {
    let (dx, dy) = (dx as f64, dy as f64);
    cell_size_m * (dx * dx + dy * dy).sqrt()
}

impl Searcher {
    pub fn new() -> Self {
        Self::default()
    }

    /// Bytes held by this searcher's arrays (for memory reports).
    pub fn memory_bytes(&self) -> usize {
        self.nodes.capacity() * std::mem::size_of::<NodeState>()
            + self.queue.capacity() * std::mem::size_of::<OpenEntry>()
    }

    /// The goal's g-value of the last successful search, in the algorithm's own cost
    /// (Eq. 8-9 for riskA*, metres for A*, the RA* cost for RA*); `None` before the first
    /// success or after a failed search.
    pub fn last_goal_g(&self) -> Option<f64> {
        self.last_goal_g
    }

    /// Sizes the per-cell state for a map of `n` cells, fallibly: an allocation failure would
    /// abort the process, and the loaders accept maps of up to 2^31 cells (32 GiB of state).
    /// Called before the search proper, so that the search loop compiles as without it.
    #[inline(never)]
    fn size_for(&mut self, n: usize) -> Result<(), PlanError> {
        if self.nodes.len() != n {
            self.nodes = Vec::new();
            let mut nodes = Vec::new();
            nodes
                .try_reserve_exact(n)
                .map_err(|_| PlanError::OutOfMemory {
                    cells: n,
                    bytes: n.saturating_mul(std::mem::size_of::<NodeState>()),
                })?;
            nodes.resize(n, NodeState::default());
            self.nodes = nodes;
            self.generation = 0;
        }
        Ok(())
    }

    /// Prepares the per-cell state (sized by [`Searcher::size_for`]) for a new search; O(1)
    /// unless the generation counter wrapped.
    fn reset(&mut self, n: usize) {
        debug_assert_eq!(self.nodes.len(), n);
        self.generation += 1;
        if self.generation >= u32::MAX / 2 {
            for s in &mut self.nodes {
                s.stamp = 0;
            }
            self.generation = 1;
        }
        self.last_goal_g = None;
    }

    /// One search from `start` to `goal` inside `region`. Cells outside the region are never
    /// entered (the start is always accepted); side cells of a diagonal move only need to be
    /// flyable.
    pub fn search<R: Region>(
        &mut self,
        grid: &RiskGrid,
        start: Cell,
        goal: Cell,
        opts: &PlanOptions,
        region: &R,
        budget: &Budget<'_>,
    ) -> Result<GridPath, PlanError> {
        self.size_for(grid.len())?;
        self.search_impl(grid, start, goal, opts, region, budget, None)
    }

    /// [`Searcher::search`] for riskA*, guided by the largest of Eq. 11 and the landmark
    /// bounds of `landmarks` (see [`crate::landmarks`]): for `k <= 1` the same cost as
    /// Eq. 11 alone, with fewer expansions. The set must have been built on `grid` or on a
    /// map whose risk-costs are nowhere higher than `grid`'s ([`Landmarks::admissible_on`]);
    /// otherwise paths stay valid but may cost more than the optimum.
    #[allow(clippy::too_many_arguments)]
    pub fn search_guided<R: Region>(
        &mut self,
        grid: &RiskGrid,
        start: Cell,
        goal: Cell,
        opts: &PlanOptions,
        region: &R,
        budget: &Budget<'_>,
        landmarks: &Landmarks,
    ) -> Result<GridPath, PlanError> {
        self.size_for(grid.len())?;
        self.search_impl(grid, start, goal, opts, region, budget, Some(landmarks))
    }

    #[allow(clippy::too_many_arguments)]
    fn search_impl<R: Region>(
        &mut self,
        grid: &RiskGrid,
        start: Cell,
        goal: Cell,
        opts: &PlanOptions,
        region: &R,
        budget: &Budget<'_>,
        landmarks: Option<&Landmarks>,
    ) -> Result<GridPath, PlanError> {
        check_endpoints(grid, start, goal)?;
        if let Some(lm) = landmarks {
            if opts.algorithm != Algorithm::RiskAStar {
                return Err(PlanError::BadOption(format!(
                    "landmark bounds are motion costs: they guide riskA* only, not {}",
                    opts.algorithm
                )));
            }
            if !lm.fits(grid) {
                return Err(PlanError::BadOption(
                    "the landmark set was built for a map of another size or cell size".into(),
                ));
            }
        }
        if !(opts.k.is_finite() && opts.k >= 0.0) {
            return Err(PlanError::BadOption(format!(
                "k must be a finite number >= 0, got {}",
                opts.k
            )));
        }
        if !(opts.ra_weight.is_finite() && opts.ra_weight >= 0.0) {
            return Err(PlanError::BadOption(format!(
                "ra_weight must be a finite number >= 0, got {}",
                opts.ra_weight
            )));
        }
        let cs = grid.cell_size_m();
        let k = opts.k;
        // `spread`: a bound on how far above the popped node's `f` a successor's `f` can be
        // (edge cost + k times the largest heuristic step), which sizes the queue's buckets.
        match opts.algorithm {
            Algorithm::RiskAStar => {
                let r_min = grid.min_flyable_risk();
                let r_goal = grid.risk(goal);
                let edge = |ra: f64, rb: f64, half: f64| (ra + rb) * half;
                if let Some(lm) = landmarks {
                    return self.run_guided(grid, start, goal, region, budget, k, lm);
                }
                let heur =
                    move |_: usize, r_n: f64, d: f64| k * risk_heuristic(r_n, r_goal, d, cs, r_min);
                let spread = cs * (SQRT2 + k * (0.5 + SQRT2 * r_min));
                self.start_run(grid, start, goal, region, budget, spread, edge, heur)
            }
            Algorithm::AStar => {
                let edge = |_: f64, _: f64, half: f64| 2.0 * half;
                let heur = move |_: usize, _: f64, d: f64| k * d;
                let spread = cs * SQRT2 * (1.0 + k);
                self.start_run(grid, start, goal, region, budget, spread, edge, heur)
            }
            Algorithm::RaStar => {
                let w = opts.ra_weight * cs;
                let edge = move |_: f64, rb: f64, half: f64| 2.0 * half + w * rb;
                let heur = move |_: usize, _: f64, d: f64| k * d;
                let spread = cs * SQRT2 * (1.0 + k) + w;
                self.start_run(grid, start, goal, region, budget, spread, edge, heur)
            }
        }
    }

    /// riskA* with the landmark bounds beside Eq. 11. Kept out of line, so that the engine
    /// instances of the unguided searches are compiled as before (inlined here too, the
    /// Eq. 11 search ran about 1 % more instructions).
    #[allow(clippy::too_many_arguments)]
    #[inline(never)]
    fn run_guided<R: Region>(
        &mut self,
        grid: &RiskGrid,
        start: Cell,
        goal: Cell,
        region: &R,
        budget: &Budget<'_>,
        k: f64,
        lm: &Landmarks,
    ) -> Result<GridPath, PlanError> {
        let cs = grid.cell_size_m();
        let r_min = grid.min_flyable_risk();
        let r_goal = grid.risk(goal);
        let edge = |ra: f64, rb: f64, half: f64| (ra + rb) * half;
        let goal_row = lm.row(grid.index(goal));
        let heur = move |i: usize, r_n: f64, d: f64| {
            let eq11 = risk_heuristic(r_n, r_goal, d, cs, r_min);
            k * eq11.max(landmarks::bound(lm.row(i), goal_row))
        };
        // A landmark term changes by at most the costliest move (risk 1).
        let step = (0.5 + SQRT2 * r_min).max(SQRT2);
        let spread = cs * (SQRT2 + k * step);
        self.start_run(grid, start, goal, region, budget, spread, edge, heur)
    }

    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn start_run<R: Region>(
        &mut self,
        grid: &RiskGrid,
        start: Cell,
        goal: Cell,
        region: &R,
        budget: &Budget<'_>,
        spread: f64,
        edge: impl Fn(f64, f64, f64) -> f64,
        heur: impl Fn(usize, f64, f64) -> f64,
    ) -> Result<GridPath, PlanError> {
        self.reset(grid.len());
        self.queue.reset(spread);
        let open_stamp = self.generation * 2;
        #[cfg(test)]
        if self.binary_heap {
            let mut heap = BinaryHeap::new();
            let expanded = run(
                &mut self.nodes,
                &mut heap,
                open_stamp,
                grid,
                start,
                goal,
                region,
                budget,
                edge,
                heur,
            )?;
            self.last_goal_g = Some(self.nodes[grid.index(goal)].g);
            return Ok(self.reconstruct(grid, start, goal, expanded));
        }
        let expanded = run(
            &mut self.nodes,
            &mut self.queue,
            open_stamp,
            grid,
            start,
            goal,
            region,
            budget,
            edge,
            heur,
        )?;
        self.last_goal_g = Some(self.nodes[grid.index(goal)].g);
        Ok(self.reconstruct(grid, start, goal, expanded))
    }

    fn reconstruct(&self, grid: &RiskGrid, start: Cell, goal: Cell, expanded: u64) -> GridPath {
        let mut cells = Vec::new();
        let mut i = grid.index(goal) as u32;
        let si = grid.index(start) as u32;
        loop {
            cells.push(grid.cell_of(i as usize));
            if i == si {
                break;
            }
            i = self.nodes[i as usize].parent;
        }
        cells.reverse();
        let mut p = GridPath::from_cells(grid, cells);
        p.expanded = expanded;
        p
    }
}

/// Exact division of cell indices by the grid width with one multiplication (Granlund &
/// Montgomery 1994): with `m = floor(2^64 / d) + 1`, `(n * m) >> 64 == n / d` for every
/// `n, d < 2^32` (the error term `n (m - 2^64 / d) / 2^64 < 2^-32 <= 1 / d`). A hardware
/// division per expansion costs more than the rest of the index arithmetic together.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FastDiv {
    m: u64,
}

impl FastDiv {
    pub(crate) fn new(d: usize) -> Self {
        debug_assert!(d > 0 && d < 1 << 32);
        Self {
            m: (u64::MAX / d as u64).wrapping_add(1),
        }
    }

    #[inline(always)]
    pub(crate) fn div(self, n: usize) -> usize {
        if self.m == 0 {
            n // d == 1: 2^64 / d does not fit, and n / 1 == n
        } else {
            ((n as u128 * self.m as u128) >> 64) as usize
        }
    }
}

/// The eight moves `(dx, dy)` in the order the interior scan numbers them.
const DIRS: [(isize, isize); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (1, 1),
    (-1, 1),
    (0, -1),
    (1, -1),
    (-1, -1),
];

/// The three cells of a row centred on index `c` (`c >= 1`, `c + 1 < s.len()`).
#[inline(always)]
fn row3<T>(s: &[T], c: usize) -> &[T; 3] {
    s[c - 1..c + 2].try_into().unwrap()
}

/// Alg. 1 over the grid graph; returns the number of expanded cells when the goal is closed.
/// `edge(r_a, r_b, half)` is the motion cost of a move of length `2 * half` and
/// `heur(index, r_n, dist_to_goal)` the weighted heuristic `k h`; `h(goal) = 0`.
/// `nodes[i].stamp == open_stamp` marks a cell reached in this search, `open_stamp + 1` a
/// closed one (whose `g` is then `-inf`, the goal's excepted).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn run<R: Region, Q: OpenSet>(
    nodes: &mut [NodeState],
    open: &mut Q,
    open_stamp: u32,
    grid: &RiskGrid,
    start: Cell,
    goal: Cell,
    region: &R,
    budget: &Budget<'_>,
    edge: impl Fn(f64, f64, f64) -> f64,
    heur: impl Fn(usize, f64, f64) -> f64,
) -> Result<u64, PlanError> {
    let closed_stamp = open_stamp + 1;
    let w = grid.width() as usize;
    let h = grid.height() as usize;
    let cs = grid.cell_size_m();
    // Half the length of each move, as `edge` takes it: `0.5 * (r_a + r_b) * d` (Eq. 9) is
    // then one multiplication, `(r_a + r_b) * (d / 2)`, with the same result (halving is exact).
    let half_orth = 0.5 * cs;
    let half_diag = 0.5 * (cs * SQRT2);
    let (gx, gy) = (goal.x as i64, goal.y as i64);
    let si = grid.index(start);
    let gi = grid.index(goal);
    let values = grid.values();
    let div_w = FastDiv::new(w);
    // Index offsets of `DIRS`.
    let offs = DIRS.map(|(dx, dy)| dx + dy * w as isize);
    let h_at = |i: usize, x: usize, y: usize, r: f64| -> f64 {
        heur(i, r, cell_distance(x as i64 - gx, y as i64 - gy, cs))
    };
    nodes[si] = NodeState {
        g: 0.0,
        parent: u32::MAX,
        stamp: open_stamp,
    };
    open.push(OpenEntry::new(
        if si == gi {
            0.0
        } else {
            h_at(si, start.x as usize, start.y as usize, values[si] as f64)
        },
        values[si],
        si as u32,
    ));
    let mut expanded: u64 = 0;
    let check_every = budget.check_every.max(1);
    let mut until_check = check_every;
    while let Some(e) = open.pop(|i| nodes[i as usize].stamp == closed_stamp) {
        let bi = e.idx() as usize;
        if nodes[bi].stamp == closed_stamp {
            continue; // a stale duplicate (lazy deletion)
        }
        nodes[bi].stamp = closed_stamp;
        if bi == gi {
            return Ok(expanded);
        }
        if expanded >= budget.max_expansions {
            return Err(PlanError::BudgetExhausted { expanded });
        }
        expanded += 1;
        until_check -= 1;
        if until_check == 0 {
            until_check = check_every;
            if let Some(stop) = budget.should_stop
                && stop()
            {
                return Err(PlanError::Cancelled { expanded });
            }
        }
        let by = div_w.div(bi);
        let bx = bi - by * w;
        let gb = nodes[bi].g;
        // A closed cell keeps `g = -inf` (its `g` is not needed after its expansion; the
        // goal's is kept, since the search returns before this), so that no move improves it.
        nodes[bi].g = f64::NEG_INFINITY;
        let rb = values[bi] as f64;
        // Whether a move reaching a cell in state `st` with `g = gn` improves it: not seen in
        // this search (older stamps are smaller), or open with a worse g; closed cells are
        // never reopened (Alg. 1 line 13): their stamp is not older and their `g` is `-inf`.
        // Non-short-circuit operator: no branch (none in the interior scan).
        let improves = |st: NodeState, gn: f64| -> bool { (st.stamp < open_stamp) | (gn < st.g) };
        // Opens (or reopens with a better g) cell `ni` = (`nx`, `ny`) reached from `bi`.
        macro_rules! open_cell {
            ($ni:expr, $nx:expr, $ny:expr, $gn:expr, $rn32:expr) => {{
                let (ni, gn, rn32): (usize, f64, f32) = ($ni, $gn, $rn32);
                nodes[ni] = NodeState {
                    g: gn,
                    parent: bi as u32,
                    stamp: open_stamp,
                };
                let hn = if ni == gi {
                    0.0
                } else {
                    h_at(ni, $nx, $ny, rn32 as f64)
                };
                open.push(OpenEntry::new(gn + hn, rn32, ni as u32));
            }};
        }
        // Relaxes the move to cell `ni` = (`nx`, `ny`), `d` half its length (Alg. 1 lines 13-17).
        macro_rules! relax {
            ($ni:expr, $nx:expr, $ny:expr, $d:expr) => {{
                let ni: usize = $ni;
                let rn32 = values[ni];
                let gn = gb + edge(rb, rn32 as f64, $d);
                if improves(nodes[ni], gn) && region.allows($nx as u32, $ny as u32) {
                    open_cell!(ni, $nx, $ny, gn, rn32);
                }
            }};
        }
        // Interior cells (all eight neighbours inside the map): the moves are tested without
        // branches and the improving ones collected first, so that the only data-dependent
        // branches are the loop over the (few) improvements. The order in which one
        // expansion pushes its successors does not matter: the open set orders by key.
        if (bx.wrapping_sub(1) < w.saturating_sub(2)) & (by.wrapping_sub(1) < h.saturating_sub(2)) {
            // `g` of each move (index = bit of `better`); the moves in `DIRS` order.
            let mut gs = [0.0f64; 8];
            let mut better = 0u32;
            {
                let (vu, vm, vd) = (row3(values, bi - w), row3(values, bi), row3(values, bi + w));
                let nodes: &[NodeState] = nodes;
                let (nu, nm, nd) = (row3(nodes, bi - w), row3(nodes, bi), row3(nodes, bi + w));
                // Flyable orthogonal neighbours; they are also the side cells that decide
                // whether a diagonal move is allowed (no corner cutting).
                let fe = vm[2] < NO_FLY;
                let fw = vm[0] < NO_FLY;
                let fs = vd[1] < NO_FLY;
                let fnn = vu[1] < NO_FLY;
                macro_rules! consider {
                    ($j:literal, $ok:expr, $st:expr, $rn:expr, $d:expr) => {{
                        let st: NodeState = $st;
                        let gn = gb + edge(rb, $rn as f64, $d);
                        let b = $ok & improves(st, gn);
                        gs[$j] = gn;
                        better |= (b as u32) << $j;
                    }};
                }
                consider!(0, fe, nm[2], vm[2], half_orth);
                consider!(1, fw, nm[0], vm[0], half_orth);
                consider!(2, fs, nd[1], vd[1], half_orth);
                consider!(3, fs & fe & (vd[2] < NO_FLY), nd[2], vd[2], half_diag);
                consider!(4, fs & fw & (vd[0] < NO_FLY), nd[0], vd[0], half_diag);
                consider!(5, fnn, nu[1], vu[1], half_orth);
                consider!(6, fnn & fe & (vu[2] < NO_FLY), nu[2], vu[2], half_diag);
                consider!(7, fnn & fw & (vu[0] < NO_FLY), nu[0], vu[0], half_diag);
            }
            while better != 0 {
                let j = better.trailing_zeros() as usize & 7;
                better &= better - 1;
                let (dx, dy) = DIRS[j];
                let nx = bx.wrapping_add_signed(dx);
                let ny = by.wrapping_add_signed(dy);
                let ni = bi.wrapping_add_signed(offs[j]);
                if region.allows(nx as u32, ny as u32) {
                    open_cell!(ni, nx, ny, gs[j], values[ni]);
                }
            }
            continue;
        }
        // Border cells. Flyable orthogonal neighbours first: they are also the side cells
        // that decide whether a diagonal move is allowed (no corner cutting).
        let fe = bx + 1 < w && values[bi + 1] < NO_FLY;
        let fw = bx > 0 && values[bi - 1] < NO_FLY;
        let fs = by + 1 < h && values[bi + w] < NO_FLY;
        let fnn = by > 0 && values[bi - w] < NO_FLY;
        if fe {
            relax!(bi + 1, bx + 1, by, half_orth);
        }
        if fw {
            relax!(bi - 1, bx - 1, by, half_orth);
        }
        if fs {
            relax!(bi + w, bx, by + 1, half_orth);
            if fe && values[bi + w + 1] < NO_FLY {
                relax!(bi + w + 1, bx + 1, by + 1, half_diag);
            }
            if fw && values[bi + w - 1] < NO_FLY {
                relax!(bi + w - 1, bx - 1, by + 1, half_diag);
            }
        }
        if fnn {
            relax!(bi - w, bx, by - 1, half_orth);
            if fe && values[bi - w + 1] < NO_FLY {
                relax!(bi - w + 1, bx + 1, by - 1, half_diag);
            }
            if fw && values[bi - w - 1] < NO_FLY {
                relax!(bi - w - 1, bx - 1, by - 1, half_diag);
            }
        }
    }
    Err(PlanError::NoPath {
        start,
        goal,
        expanded,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn random_case(rng: &mut SplitMix64) -> (RiskGrid, Cell, Cell) {
        let w = 2 + rng.below(40) as u32;
        let h = 2 + rng.below(40) as u32;
        let quantize = rng.below(2) == 0;
        let mut v: Vec<f32> = (0..w * h)
            .map(|_| {
                let r = rng.next_f64();
                if quantize {
                    (0.1 + 0.25 * (r * 3.99).floor()) as f32
                } else if r < 0.15 {
                    1.0
                } else {
                    r as f32
                }
            })
            .collect();
        let s = Cell::new(rng.below(w as u64) as u32, rng.below(h as u64) as u32);
        let g = Cell::new(rng.below(w as u64) as u32, rng.below(h as u64) as u32);
        v[(s.y * w + s.x) as usize] = 0.2;
        v[(g.y * w + g.x) as usize] = 0.2;
        let cs = [1.0, 5.0, 0.3][rng.below(3) as usize];
        (RiskGrid::new(w, h, cs, 0.01, v).unwrap(), s, g)
    }

    #[test]
    fn fast_division_is_exact() {
        let mut rng = SplitMix64::new(9);
        let mut ds: Vec<usize> = vec![1, 2, 3, 7, 64, 339, 1000, 4096, 65535, 1 << 20];
        ds.extend((0..200).map(|_| 1 + rng.below(1 << 31) as usize));
        for d in ds {
            let f = FastDiv::new(d);
            let mut ns: Vec<usize> = vec![0, 1, d - 1, d, d + 1, (1 << 31) - 1, (1 << 32) - 1];
            ns.extend((0..2000).map(|_| rng.below(1 << 32) as usize));
            for n in ns {
                assert_eq!(f.div(n), n / d, "{n} / {d}");
            }
        }
    }

    /// Entries the caller calls closed may be dropped, and only those: with closed entries
    /// skipped on both sides, the bucket queue pops what a binary heap pops. The closed set
    /// grows as the search closes cells (here: every popped index), as in `run`.
    #[test]
    fn bucket_queue_drops_closed_entries_only() {
        let mut rng = SplitMix64::new(12);
        let mut dropped = 0;
        for trial in 0..200 {
            let mut bq = BucketQueue::default();
            bq.reset([0.01, 0.5, 3.0][trial % 3]);
            let mut bh = BinaryHeap::new();
            let mut closed = [false; 48];
            let mut last = 0.0f64;
            let (mut pushed, mut popped) = (0, 0);
            for _ in 0..2000 {
                if rng.below(3) > 0 {
                    let f = last + (rng.range_f64(0.0, 4.0) * 8.0).floor() / 8.0;
                    let e = OpenEntry::new(f, 0.5, rng.below(48) as u32);
                    bq.push(e);
                    bh.push(e);
                    pushed += 1;
                } else {
                    let a = loop {
                        match bq.pop(|i| closed[i as usize]) {
                            Some(e) if closed[e.idx() as usize] => popped += 1,
                            other => break other,
                        }
                    };
                    let b = loop {
                        match bh.pop() {
                            Some(e) if closed[e.idx() as usize] => {}
                            other => break other,
                        }
                    };
                    assert_eq!(a.map(|e| e.rank()), b.map(|e| e.rank()), "trial {trial}");
                    if let Some(e) = a {
                        popped += 1;
                        last = e.f();
                        closed[e.idx() as usize] = true;
                    }
                }
            }
            while bq.pop(|_| false).is_some() {
                popped += 1;
            }
            dropped += pushed - popped;
        }
        assert!(
            dropped > 1000,
            "the filter dropped only {dropped} closed entries"
        );
    }

    #[test]
    fn bucket_queue_pops_exactly_like_a_binary_heap() {
        let mut rng = SplitMix64::new(11);
        for trial in 0..300 {
            let mut bq = BucketQueue::default();
            bq.reset([0.001, 0.5, 3.0, 100.0][trial % 4]);
            let mut bh = BinaryHeap::new();
            // Monotone keys (as with a consistent heuristic) in even trials, arbitrary ones
            // (k > 1) in odd trials; coarse values give many exact ties.
            let monotone = trial % 2 == 0;
            let mut last = 0.0f64;
            for _ in 0..3000 {
                if rng.below(3) > 0 {
                    let f = if monotone {
                        last + (rng.range_f64(0.0, 4.0) * 8.0).floor() / 8.0
                    } else {
                        (rng.range_f64(0.0, 200.0) * 4.0).floor() / 4.0
                    };
                    let e = OpenEntry::new(
                        f,
                        [0.1f32, 0.5, 0.9][rng.below(3) as usize],
                        rng.below(64) as u32,
                    );
                    bq.push(e);
                    bh.push(e);
                } else {
                    let (a, b) = (bq.pop(|_| false), bh.pop());
                    assert_eq!(a.map(|e| e.rank()), b.map(|e| e.rank()), "trial {trial}");
                    if let Some(e) = a {
                        last = e.f();
                    }
                }
            }
            while let Some(b) = bh.pop() {
                assert_eq!(bq.pop(|_| false).map(|e| e.rank()), Some(b.rank()));
            }
            assert!(bq.pop(|_| false).is_none());
        }
    }

    #[test]
    fn bucket_queue_and_binary_heap_give_identical_searches() {
        let mut rng = SplitMix64::new(5);
        let mut fast = Searcher::new();
        let mut reference = Searcher::new();
        reference.binary_heap = true;
        for _ in 0..400 {
            let (g, s, t) = random_case(&mut rng);
            for o in [
                PlanOptions::riskastar(0.0),
                PlanOptions::riskastar(0.75),
                PlanOptions::riskastar(1.0),
                PlanOptions::riskastar(3.0),
                PlanOptions::astar(),
                PlanOptions::rastar(),
            ] {
                let b = Budget::unlimited();
                let a = fast.search(&g, s, t, &o, &Everywhere, &b);
                let r = reference.search(&g, s, t, &o, &Everywhere, &b);
                assert_eq!(a, r, "{o:?}");
            }
        }
    }

    #[test]
    fn interior_scan_matches_the_border_code() {
        // The same map inside a one-cell no-fly frame: every former border cell is now
        // interior (branch-free scan) instead of going through the per-move border code. Cell
        // indices keep their order, so the Alg. 1 order, and with it the path and the number
        // of expansions, must be the same.
        let mut rng = SplitMix64::new(17);
        let mut a = Searcher::new();
        let mut b = Searcher::new();
        for _ in 0..300 {
            let (g, s, t) = random_case(&mut rng);
            let (w, h) = (g.width(), g.height());
            let mut v = vec![NO_FLY; ((w + 2) * (h + 2)) as usize];
            for y in 0..h {
                for x in 0..w {
                    v[((y + 1) * (w + 2) + x + 1) as usize] = g.risk(Cell::new(x, y)) as f32;
                }
            }
            let framed = RiskGrid::new(w + 2, h + 2, g.cell_size_m(), 0.01, v).unwrap();
            assert_eq!(framed.min_flyable_risk(), g.min_flyable_risk());
            let shift = |c: Cell| Cell::new(c.x + 1, c.y + 1);
            let win = Window {
                x0: 0,
                y0: 0,
                x1: w / 2,
                y1: h - 1,
            };
            let win2 = Window {
                x0: 1,
                y0: 1,
                x1: w / 2 + 1,
                y1: h,
            };
            for o in [
                PlanOptions::riskastar(0.0),
                PlanOptions::riskastar(1.0),
                PlanOptions::riskastar(3.0),
                PlanOptions::astar(),
                PlanOptions::rastar(),
            ] {
                let bu = Budget::unlimited();
                let p = a.search(&g, s, t, &o, &Everywhere, &bu);
                let q = b.search(&framed, shift(s), shift(t), &o, &Everywhere, &bu);
                let p2 = a.search(&g, s, t, &o, &win, &bu);
                let q2 = b.search(&framed, shift(s), shift(t), &o, &win2, &bu);
                for (p, q) in [(p, q), (p2, q2)] {
                    match (p, q) {
                        (Ok(p), Ok(q)) => {
                            let moved: Vec<Cell> = p.cells.iter().map(|&c| shift(c)).collect();
                            assert_eq!(moved, q.cells, "{o:?}");
                            assert_eq!(p.expanded, q.expanded, "{o:?}");
                            assert_eq!(p.cost.to_bits(), q.cost.to_bits(), "{o:?}");
                        }
                        (
                            Err(PlanError::NoPath { expanded: e1, .. }),
                            Err(PlanError::NoPath { expanded: e2, .. }),
                        ) => {
                            assert_eq!(e1, e2, "{o:?}");
                        }
                        (p, q) => panic!("{o:?}: {p:?} vs {q:?}"),
                    }
                }
            }
        }
    }

    #[test]
    fn ties_pop_lower_risk_first() {
        let e = OpenEntry::new;
        let mut bq = BucketQueue::default();
        bq.reset(1.0);
        let mut bh = BinaryHeap::new();
        for x in [
            e(2.0, 0.7, 1),
            e(2.0, 0.2, 9),
            e(1.5, 0.9, 4),
            e(2.0, 0.2, 3),
        ] {
            bq.push(x);
            bh.push(x);
        }
        for want in [(1.5, 0.9, 4), (2.0, 0.2, 3), (2.0, 0.2, 9), (2.0, 0.7, 1)] {
            for got in [bq.pop(|_| false).unwrap(), bh.pop().unwrap()] {
                assert_eq!((got.f(), got.r(), got.idx()), want);
            }
        }
    }

    #[test]
    fn heuristic_is_eq11_admissible_and_consistent() {
        // Eq. 11 by hand: r_n = 0.4, r_goal = 0.6, 10 m to the goal, 2 m cells, r_min = 0.1.
        let h = risk_heuristic(0.4, 0.6, 10.0, 2.0, 0.1);
        assert!((h - (0.5 * 1.0 * 2.0 + 8.0 * 0.1)).abs() < 1e-12);
        assert_eq!(risk_heuristic(0.4, 0.4, 0.0, 2.0, 0.1), 0.0);
        // Consistency h(a) <= c(a, b) + h(b) over every move of random grids (the basis of
        // the optimality proof; h(goal) = 0), hence admissibility along any path.
        let mut rng = SplitMix64::new(3);
        for _ in 0..200 {
            let (g, _, t) = random_case(&mut rng);
            let cs = g.cell_size_m();
            let r_min = g.min_flyable_risk();
            let hh = |c: Cell| {
                let d = cell_distance(c.x as i64 - t.x as i64, c.y as i64 - t.y as i64, cs);
                risk_heuristic(g.risk(c), g.risk(t), d, cs, r_min)
            };
            for y in 0..g.height() {
                for x in 0..g.width() {
                    let a = Cell::new(x, y);
                    for (dx, dy) in [(1i64, 0i64), (0, 1), (1, 1), (1, -1)] {
                        let (bx, by) = (x as i64 + dx, y as i64 + dy);
                        if !g.contains(bx, by) {
                            continue;
                        }
                        let b = Cell::new(bx as u32, by as u32);
                        if g.is_no_fly(a) || g.is_no_fly(b) {
                            continue;
                        }
                        let c = 0.5
                            * (g.risk(a) + g.risk(b))
                            * cs
                            * ((dx * dx + dy * dy) as f64).sqrt();
                        for (p, q) in [(a, b), (b, a)] {
                            assert!(hh(p) <= c + hh(q) + 1e-12, "{p} -> {q}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn straight_line_on_uniform_map() {
        let g = RiskGrid::uniform(10, 5, 5.0, 0.5).unwrap();
        let p = plan(
            &g,
            Cell::new(0, 2),
            Cell::new(9, 2),
            &PlanOptions::default(),
            &Budget::unlimited(),
        )
        .unwrap();
        assert_eq!(p.cells.len(), 10);
        assert!((p.length_m - 45.0).abs() < 1e-9);
        assert!((p.cost - 22.5).abs() < 1e-6);
    }

    #[test]
    fn avoids_high_risk_when_cheaper() {
        // A wall of 0.9 risk with a gap of 0.1 risk at the bottom.
        let mut v = vec![0.05f32; 7 * 7];
        for y in 0..6 {
            v[y * 7 + 3] = 0.99;
        }
        let g = RiskGrid::new(7, 7, 1.0, 0.01, v).unwrap();
        let p = plan(
            &g,
            Cell::new(0, 0),
            Cell::new(6, 0),
            &PlanOptions::riskastar(1.0),
            &Budget::unlimited(),
        )
        .unwrap();
        assert!(p.cells.contains(&Cell::new(3, 6)));
        let a = plan(
            &g,
            Cell::new(0, 0),
            Cell::new(6, 0),
            &PlanOptions::astar(),
            &Budget::unlimited(),
        )
        .unwrap();
        assert!(a.length_m < p.length_m && a.cost > p.cost);
    }

    #[test]
    fn errors_name_the_problem() {
        let mut g = RiskGrid::uniform(4, 4, 1.0, 0.5).unwrap();
        g.set(Cell::new(1, 1), 1.0).unwrap();
        let o = PlanOptions::default();
        let b = Budget::unlimited();
        assert_eq!(
            plan(&g, Cell::new(1, 1), Cell::new(3, 3), &o, &b)
                .unwrap_err()
                .to_string(),
            "start cell (1, 1) is a no-fly cell"
        );
        assert!(matches!(
            plan(&g, Cell::new(0, 0), Cell::new(4, 0), &o, &b),
            Err(PlanError::GoalOutside(_))
        ));
        // Wall off the goal.
        for (x, y) in [(2, 3), (2, 2), (3, 2)] {
            g.set(Cell::new(x, y), 1.0).unwrap();
        }
        assert!(matches!(
            plan(&g, Cell::new(0, 0), Cell::new(3, 3), &o, &b),
            Err(PlanError::NoPath { .. })
        ));
    }

    #[test]
    fn no_corner_cutting() {
        // Two no-fly cells meeting at a corner: the diagonal between them is forbidden.
        let mut g = RiskGrid::uniform(3, 3, 1.0, 0.5).unwrap();
        g.set(Cell::new(1, 0), 1.0).unwrap();
        g.set(Cell::new(0, 1), 1.0).unwrap();
        let r = plan(
            &g,
            Cell::new(0, 0),
            Cell::new(1, 1),
            &PlanOptions::default(),
            &Budget::unlimited(),
        );
        assert!(matches!(r, Err(PlanError::NoPath { .. })));
    }

    #[test]
    fn budget_and_cancel() {
        let g = RiskGrid::uniform(100, 100, 1.0, 0.5).unwrap();
        let o = PlanOptions::riskastar(0.0);
        let r = plan(
            &g,
            Cell::new(0, 0),
            Cell::new(99, 99),
            &o,
            &Budget::expansions(10),
        );
        assert_eq!(r, Err(PlanError::BudgetExhausted { expanded: 10 }));
        let stop = || true;
        let b = Budget {
            check_every: 5,
            ..Budget::unlimited()
        }
        .with_stop(&stop);
        assert_eq!(
            plan(&g, Cell::new(0, 0), Cell::new(99, 99), &o, &b),
            Err(PlanError::Cancelled { expanded: 5 })
        );
    }

    /// State the machine cannot hold is an error, not an abort, and the searcher stays
    /// usable: a size whose byte count overflows, one no allocator can grant (16 PiB, beyond
    /// a 64-bit process's address space even where the kernel overcommits), then a normal
    /// search on the same searcher.
    #[test]
    fn search_state_too_large_for_memory_is_an_error() {
        let mut s = Searcher::new();
        for n in [usize::MAX / 4, 1usize << 50] {
            assert_eq!(
                s.size_for(n),
                Err(PlanError::OutOfMemory {
                    cells: n,
                    bytes: n.saturating_mul(16)
                })
            );
            assert!(s.nodes.is_empty());
        }
        assert_eq!(
            PlanError::OutOfMemory {
                cells: 1 << 31,
                bytes: 1 << 35
            }
            .to_string(),
            "cannot allocate the search state of this 2147483648-cell map (34359738368 bytes): not enough memory"
        );
        let g = RiskGrid::new(4, 3, 1.0, 0.01, vec![0.5; 12]).unwrap();
        let p = s
            .search(
                &g,
                Cell::new(0, 0),
                Cell::new(3, 2),
                &PlanOptions::riskastar(1.0),
                &Everywhere,
                &Budget::unlimited(),
            )
            .unwrap();
        assert_eq!(p.cells.len(), 4);
    }

    /// A searcher carries only its stamped arrays from one search to the next: reused across
    /// searches of every outcome (found, no path, budget spent, cancelled, windowed, maps of
    /// other sizes), each search returns exactly what a fresh searcher returns.
    #[test]
    fn a_reused_searcher_equals_a_fresh_one() {
        let mut rng = SplitMix64::new(23);
        let mut reused = Searcher::new();
        let (mut aborted, mut found) = (0, 0);
        let stop = || true;
        for trial in 0..1500 {
            let (g, s, t) = random_case(&mut rng);
            let o = [
                PlanOptions::riskastar(0.0),
                PlanOptions::riskastar(1.0),
                PlanOptions::riskastar(3.0),
                PlanOptions::astar(),
                PlanOptions::rastar(),
            ][trial % 5];
            let budget = match rng.below(4) {
                0 => Budget::expansions(rng.below(60)),
                1 => Budget {
                    check_every: 1 + rng.below(30) as u32,
                    ..Budget::unlimited()
                }
                .with_stop(&stop),
                _ => Budget::unlimited(),
            };
            let win = Window {
                x0: 0,
                y0: 0,
                x1: g.width() - 1,
                y1: rng.below(g.height() as u64) as u32,
            };
            let mut fresh = Searcher::new();
            let (a, b) = if rng.below(3) == 0 {
                (
                    reused.search(&g, s, t, &o, &win, &budget),
                    fresh.search(&g, s, t, &o, &win, &budget),
                )
            } else {
                (
                    reused.search(&g, s, t, &o, &Everywhere, &budget),
                    fresh.search(&g, s, t, &o, &Everywhere, &budget),
                )
            };
            assert_eq!(a, b, "trial {trial}: {o:?}");
            assert_eq!(
                reused.last_goal_g().map(f64::to_bits),
                fresh.last_goal_g().map(f64::to_bits),
                "trial {trial}"
            );
            match &a {
                Ok(_) => found += 1,
                Err(PlanError::BudgetExhausted { .. } | PlanError::Cancelled { .. }) => {
                    aborted += 1
                }
                Err(_) => {}
            }
        }
        assert!(found > 300 && aborted > 300, "{found} {aborted}");
    }

    #[test]
    fn start_equals_goal() {
        let g = RiskGrid::uniform(3, 3, 1.0, 0.5).unwrap();
        let p = plan(
            &g,
            Cell::new(1, 1),
            Cell::new(1, 1),
            &PlanOptions::default(),
            &Budget::unlimited(),
        )
        .unwrap();
        assert_eq!(p.cells, vec![Cell::new(1, 1)]);
        assert_eq!(p.cost, 0.0);
    }
}
