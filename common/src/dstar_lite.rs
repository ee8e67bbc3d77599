//! D* Lite (Koenig & Likhachev, AAAI 2002, the optimized version of their Fig. 4 with the key
//! modifier `k_m`): the optimal incremental peer of Borderland.
//!
//! The search runs backwards, from the goal to the (moving) start, so that when the UAV flies
//! on and the map changes only the part of the search tree the change touches is repaired. The
//! graph and the cost model are those of riskA* ([`crate::search`]): 8-connected moves, no
//! corner cutting, no-fly cells closed, and the trapezoidal edge cost of Eq. 9. Its repaired
//! path therefore costs exactly what a full riskA* with `k <= 1` finds on the new map (the
//! property tests in `common/tests/repair_props.rs` check it).
//!
//! **Heuristic.** `h(a, b) = w * cs * octile(a, b)`, with the weight `w` a lower bound of
//! every flyable risk-cost in the search's snapshot: at the start the map's `r_c,min` (the
//! smallest flyable value present, as Eq. 11 uses it), lowered when a change brings a smaller
//! one. Every edge costs at least `w` times its length and octile distance is the shortest
//! 8-connected length, so `h` is consistent and obeys the triangle inequality, which D* Lite
//! needs for `k_m`. A weight that falls would make queued keys overestimates; instead of
//! restarting the search, [`DStarLite::update_cells`] and [`DStarLite::update_rect`] then
//! re-key the queue: `g` and `rhs` are costs to the goal and do not depend on `h`, only the
//! keys (the queue's order) do, so recomputing every queued key with the new weight (and
//! `k_m = 0`) gives a state the search continues from. (The weight is never raised: a rise
//! of the smallest cell would need a scan of the map to notice.) Compared with the risk
//! floor `r_min` as the weight (0.01 where the cells start at 0.02), the repairs explore a
//! little less: see `docs/benchmarks.md`.
//!
//! **Known traps** (see `shared/design/planning-anchors.md` §1.2), and what we do:
//! - `k_m` when the start moves: [`DStarLite::move_start`] adds `h(s_last, s_start)` to `k_m`
//!   at once, so keys already queued stay lower bounds whatever is called next;
//! - keys are pairs compared lexicographically ([`Key`]'s order), never summed;
//! - the start is moved before changed cells are scanned (call `move_start`, then
//!   `update_cells`; `update_cells` never moves the start).
//!
//! **Engine.** Per-cell state (`g`, `rhs`, the risk snapshot and the queue stamp) is one
//! 24-byte record (8 + 8 + 4 + 4, no padding; at 1024^2 the search is bound by memory
//! traffic), so touching a neighbour touches one place; neighbours are enumerated with
//! the move rules resolved once per cell (the four orthogonal flyability flags decide the
//! diagonals), and cell coordinates come from an exact multiply-shift division. The queue
//! (`KeyQueue`) is a bucket queue on `k1` with an exact `(k1, k2, index)` order inside the
//! current bucket, so it pops exactly what a binary heap would (checked by a test). In a
//! raise (an under-consistent vertex) only the predecessors whose `rhs` came through the
//! raised vertex are re-derived; the raised vertex's own `rhs` is a minimum over its
//! successors, none of which changed, so it is not recomputed. Nor are those predecessors
//! re-derived at once: a predecessor's `rhs` can only rise, so its old value is a lower bound
//! of the new one, and the queued key computed from it (or from `g`, if lower) is a lower
//! bound of the new key, which is all D* Lite asks of a queued key. The `rhs` is marked
//! unknown (stored negated: `-bound`) and derived when the vertex is popped, once, after the
//! raise wave has passed its other successors, instead of once per raised neighbour it relied
//! on; if the derived key is higher than the popped one, the vertex is queued again with it.
//! Every reader of `rhs` handles the mark: keys take `min(g, |rhs|)` (a lower bound); a
//! lowering sets it only when the new value is below the bound (then it is exact) and
//! otherwise keeps the bound; a raise skips it (it will be derived from the `g` of that
//! time); the stop test derives the start's; a changed cell's is re-derived anyway; path
//! extraction reads `g` only.
//!
//! **Memory per UAV.** The search keeps, per map cell: its own snapshot of the risk-cost
//! (`f32`, 4 B: the map the search believes, so that changes are repaired against the values
//! it was built on), `g` and `rhs` (`f64`, 8 B each) and a queue stamp (`u32`, 4 B) =
//! **24 bytes per cell**, plus 24 bytes per queue entry (lazy deletion; the queue holds the
//! search frontier, typically a few percent of the cells) and the bucket ring's 512 vector
//! headers (12 KB). A 1024 x 1024 map: ~25 MB per UAV; 4096 x 4096: ~400 MB per UAV.
//! [`DStarLite::memory_bytes`] reports the actual figure; a planner serving many UAVs on large
//! maps should prefer Borderland (no per-UAV state) or cap the number of D* Lite searches it
//! keeps.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::grid::{Cell, NO_FLY, RiskGrid};
use crate::path::GridPath;
use crate::search::{Budget, FastDiv};

const SQRT2: f64 = std::f64::consts::SQRT_2;
const INF: f64 = f64::INFINITY;

/// The heuristic's weight for a smallest flyable risk-cost `r` (as the cells store it, `f32`),
/// shaved by one part in 10^9 so that `h` never exceeds the cheapest edge by a rounding error.
/// An `h` that overestimates by even one ulp breaks D* Lite's consistency argument: repaired
/// searches were seen to leave stale `g` chains that the path extraction then circled in.
fn heuristic_weight(r: f64) -> f64 {
    (r as f32 as f64) * (1.0 - 1e-9)
}

/// Bytes of per-cell state (see the module docs).
pub const BYTES_PER_CELL: usize = std::mem::size_of::<Node>();
/// Bytes per queue entry.
pub const BYTES_PER_QUEUE_ENTRY: usize = std::mem::size_of::<Entry>();

/// Why D* Lite could not produce a path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DStarError {
    #[error("cell {cell} is outside the {width} x {height} map")]
    Outside { cell: Cell, width: u32, height: u32 },
    #[error("start cell {0} is a no-fly cell")]
    StartInNoFly(Cell),
    #[error("goal cell {0} is a no-fly cell")]
    GoalInNoFly(Cell),
    #[error("new map is {got_w} x {got_h}, the search was built on {want_w} x {want_h}")]
    SizeMismatch {
        want_w: u32,
        want_h: u32,
        got_w: u32,
        got_h: u32,
    },
    #[error("no path from {start} to {goal}")]
    NoPath { start: Cell, goal: Cell },
    #[error("search budget of {expanded} expansions exhausted (the search can be resumed)")]
    BudgetExhausted { expanded: u64 },
    #[error("search cancelled after {expanded} expansions (the search can be resumed)")]
    Cancelled { expanded: u64 },
    #[error("shortest path not computed yet: call compute_shortest_path first")]
    NotComputed,
}

/// A D* Lite priority: `[min(g, rhs) + h(s_start, s) + k_m ; min(g, rhs)]`, compared
/// lexicographically. Both parts are never negative (nor NaN), so the order is also that of
/// their IEEE-754 bit patterns, which the queue uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Key(pub f64, pub f64);

impl Key {
    #[inline]
    fn bits(&self) -> (u64, u64) {
        (self.0.to_bits(), self.1.to_bits())
    }
    #[inline]
    fn lt(&self, o: &Key) -> bool {
        self.bits() < o.bits()
    }
}

/// A queue entry: a key, the cell and the stamp it was pushed with (the entry is live while
/// the cell's stamp still equals it: lazy deletion).
#[derive(Debug, Clone, Copy)]
struct Entry {
    key: Key,
    idx: u32,
    stamp: u32,
}

impl Entry {
    /// The total order of the queue: `k1`, then `k2`, then the cell index (determinism).
    #[inline]
    fn rank(&self) -> (u128, u32) {
        let (a, b) = self.key.bits();
        (((a as u128) << 64) | b as u128, self.idx)
    }
}
impl PartialEq for Entry {
    fn eq(&self, o: &Self) -> bool {
        self.rank() == o.rank()
    }
}
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Entry {
    /// Reversed: `BinaryHeap` pops the smallest rank.
    #[inline]
    fn cmp(&self, o: &Self) -> Ordering {
        o.rank().cmp(&self.rank())
    }
}

/// Number of buckets in [`KeyQueue`]'s ring. 512 rather than 2048: fewer, fuller buckets mean
/// fewer `advance` calls (each a swap, a filter and a sort) and a ring that stays in L1; at
/// 1024^2 the repairs were about 5 % faster (`docs/benchmarks.md`, step 10).
const RING: usize = 512;

/// D* Lite's priority queue: a bucket queue on `k1` (bucket `floor(k1 / delta)`) with an
/// exact order inside the current bucket.
///
/// - `now` holds the current bucket `cur`, sorted in the full [`Entry`] order (best last);
///   every other entry has a larger bucket, hence a larger `k1`, so the last entry of `now`
///   is the exact minimum of the queue whatever the keys.
/// - `ring[b % RING]` holds bucket `b` for `cur < b < cur + RING`; `far` (a binary heap) holds
///   the rest and joins `now` when `cur` reaches it.
/// - `low` collects entries pushed below `cur`; before the next pop the queue is rebuilt
///   around its new minimum ([`KeyQueue::rebase`]).
///
/// Within one `ComputeShortestPath` the popped keys never decrease (Koenig & Likhachev 2002,
/// with a consistent heuristic), and the keys pushed while a vertex is processed lie at most
/// one edge cost (plus one heuristic step) above the popped one when it is made consistent:
/// `delta` is sized so that the ring spans twice that. Keys pushed below `cur` come from
/// changed cells and a moved start, between two calls: `compute_shortest_path` rebases
/// first, dropping stale entries on the way, so the repair runs on buckets too.
#[derive(Debug, Clone)]
struct KeyQueue {
    inv_delta: f64,
    cur: u64,
    now: Vec<Entry>,
    low: Vec<Entry>,
    ring: Vec<Vec<Entry>>,
    in_ring: usize,
    far: BinaryHeap<Entry>,
}

impl KeyQueue {
    /// An empty queue whose pushes while a vertex is made consistent lie within `spread`
    /// above the popped `k1` (any positive value is correct; a good bound is fast).
    fn new(spread: f64) -> Self {
        let delta = spread / (RING / 2) as f64;
        Self {
            inv_delta: if delta.is_finite() && delta > 0.0 {
                1.0 / delta
            } else {
                1.0
            },
            cur: 0,
            now: Vec::new(),
            low: Vec::new(),
            ring: (0..RING).map(|_| Vec::new()).collect(),
            in_ring: 0,
            far: BinaryHeap::new(),
        }
    }

    #[inline]
    fn bucket(&self, k1: f64) -> u64 {
        // Saturating conversion; `k1` is never negative. Through `i64`: one instruction and a
        // clamp instead of the branchy `u64` sequence, and still monotone.
        (k1 * self.inv_delta) as i64 as u64
    }

    fn clear(&mut self) {
        self.now.clear();
        self.low.clear();
        self.far.clear();
        for v in &mut self.ring {
            v.clear();
        }
        self.in_ring = 0;
        self.cur = 0;
    }

    fn len(&self) -> usize {
        self.now.len() + self.low.len() + self.in_ring + self.far.len()
    }

    fn capacity(&self) -> usize {
        self.now.capacity()
            + self.low.capacity()
            + self.far.capacity()
            + self.ring.iter().map(Vec::capacity).sum::<usize>()
    }

    /// Bytes of the ring's vector headers.
    fn fixed_bytes(&self) -> usize {
        self.ring.len() * std::mem::size_of::<Vec<Entry>>()
    }

    fn sort_now(&mut self) {
        self.now
            .sort_unstable_by_key(|e| std::cmp::Reverse(e.rank()));
    }

    #[inline(always)]
    fn push(&mut self, e: Entry) {
        let b = self.bucket(e.key.0);
        if b > self.cur {
            if b - self.cur < RING as u64 {
                self.ring[(b % RING as u64) as usize].push(e);
                self.in_ring += 1;
            } else {
                self.far.push(e);
            }
        } else if b == self.cur {
            let k = e.rank();
            let pos = self.now.partition_point(|x| x.rank() > k);
            self.now.insert(pos, e);
        } else {
            self.low.push(e);
        }
    }

    /// The minimum entry, live or stale.
    #[cfg(test)]
    fn peek(&mut self) -> Option<Entry> {
        self.peek_live(|_| true)
    }

    /// The minimum entry among those `live` did not reject when their bucket became the
    /// current one (they may have gone stale since). `live` must reject only entries that
    /// can never be live again (a superseded stamp): dropping them before the bucket is
    /// sorted changes nothing but the sort's work, which they would otherwise dominate (in a
    /// repair about two in three popped entries are stale).
    #[inline]
    fn peek_live(&mut self, live: impl Fn(&Entry) -> bool) -> Option<Entry> {
        if !self.low.is_empty() {
            self.rebase(&live);
        }
        if self.now.is_empty() && !self.advance(&live) {
            return None;
        }
        self.now.last().copied()
    }

    /// Removes the minimum entry (call after `peek` returned one).
    #[inline]
    fn pop(&mut self) {
        self.now.pop();
    }

    /// Moves `cur` to the next bucket holding entries `live` accepts and makes it `now`
    /// (the rejected ones are dropped). Called with `now` and `low` empty; false when the
    /// queue is empty.
    #[cold]
    fn advance(&mut self, live: impl Fn(&Entry) -> bool) -> bool {
        loop {
            if self.in_ring == 0 {
                match self.far.peek() {
                    None => return false,
                    Some(e) => self.cur = self.cur.max(self.bucket(e.key.0)),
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
                .is_some_and(|e| self.bucket(e.key.0) <= self.cur)
            {
                if let Some(e) = self.far.pop() {
                    self.now.push(e);
                }
            }
            self.now.retain(&live);
            if !self.now.is_empty() {
                self.sort_now();
                return true;
            }
        }
    }

    /// Empties the queue and returns the entries `live` accepts (the others are stale).
    fn take_all(&mut self, live: impl Fn(&Entry) -> bool) -> Vec<Entry> {
        let mut all: Vec<Entry> = Vec::with_capacity(self.len());
        all.extend(self.now.drain(..).filter(&live));
        all.extend(self.low.drain(..).filter(&live));
        all.extend(self.far.drain().filter(&live));
        for v in &mut self.ring {
            all.extend(v.drain(..).filter(&live));
        }
        self.in_ring = 0;
        all
    }

    /// Fills an empty queue with `entries`, the current bucket being that of their minimum.
    fn rebuild(&mut self, entries: Vec<Entry>) {
        debug_assert_eq!(self.len(), 0);
        if let Some(min) = entries.iter().map(|e| e.key.0.to_bits()).min() {
            self.cur = self.bucket(f64::from_bits(min));
        }
        for e in entries {
            if self.bucket(e.key.0) == self.cur {
                self.now.push(e);
            } else {
                self.push(e);
            }
        }
        self.sort_now();
    }

    /// If entries were pushed below the current bucket, rebuilds the queue around its
    /// smallest key, dropping the entries `live` rejects (stale ones).
    fn rebase(&mut self, live: impl Fn(&Entry) -> bool) {
        if self.low.is_empty() {
            return;
        }
        let all = self.take_all(live);
        self.rebuild(all);
    }
}

/// Search state of one cell: 24 bytes, no padding.
#[derive(Debug, Clone, Copy)]
#[repr(C)]
struct Node {
    g: f64,
    /// Exact when not negative; `-bound` while deferred (see [`Node::rhs_unknown`]).
    rhs: f64,
    /// The search's snapshot of the cell's risk-cost.
    risk: f32,
    /// 0: not queued; otherwise the stamp of the cell's live queue entry.
    stamp: u32,
}

impl Node {
    /// Whether `rhs` is deferred: then it holds `-bound`, the exact value being unknown but
    /// at least `bound` (never for the goal, whose `rhs` is 0).
    #[inline(always)]
    fn rhs_unknown(&self) -> bool {
        self.rhs.is_sign_negative()
    }

    /// `min(g, rhs)`, the key's base, with a deferred `rhs` taken at its bound: a lower bound
    /// of the exact value, which is all a queued key must be.
    #[inline(always)]
    fn key_min(&self) -> f64 {
        self.g.min(self.rhs.abs())
    }
}

/// The allowed moves out of (equivalently, into) one cell: up to 8 neighbours with their
/// coordinates and the Eq. 9 edge cost.
struct Moves {
    n: usize,
    to: [(usize, usize, usize, f64); 8],
}

/// Work done by one call of [`DStarLite::compute_shortest_path`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ComputeStats {
    /// Vertices popped and processed (made consistent, raised or re-keyed).
    pub expanded: u64,
}

/// A D* Lite search kept between map updates (one per UAV).
#[derive(Debug, Clone)]
pub struct DStarLite {
    width: u32,
    height: u32,
    cs: f64,
    /// Heuristic weight: a lower bound of every flyable risk-cost of the snapshot.
    h_floor: f64,
    nodes: Vec<Node>,
    next_stamp: u32,
    queue: KeyQueue,
    start: u32,
    /// The start's coordinates (the heuristic's origin).
    sx: usize,
    sy: usize,
    last: u32,
    goal: u32,
    km: f64,
    div_w: FastDiv,
    /// True once a `compute_shortest_path` has completed since the last change.
    computed: bool,
}

impl DStarLite {
    /// A new search on `grid` (copied into the search's own snapshot). Nothing is searched
    /// until [`compute_shortest_path`](Self::compute_shortest_path).
    pub fn new(grid: &RiskGrid, start: Cell, goal: Cell) -> Result<Self, DStarError> {
        let cs = grid.cell_size_m();
        let h_floor = heuristic_weight(grid.min_flyable_risk());
        let mut s = Self {
            width: grid.width(),
            height: grid.height(),
            cs,
            h_floor,
            nodes: grid
                .values()
                .iter()
                .map(|&risk| Node {
                    g: INF,
                    rhs: INF,
                    risk,
                    stamp: 0,
                })
                .collect(),
            next_stamp: 1,
            // The largest step of `k1` while a vertex is made consistent: one edge (risk-cost
            // below 1, a diagonal at most) plus one heuristic step.
            queue: KeyQueue::new(cs * SQRT2 * (1.0 + h_floor)),
            start: 0,
            sx: 0,
            sy: 0,
            last: 0,
            goal: 0,
            km: 0.0,
            div_w: FastDiv::new(grid.width() as usize),
            computed: false,
        };
        let si = s.check(start)?;
        let gi = s.check(goal)?;
        if s.nodes[si as usize].risk >= NO_FLY {
            return Err(DStarError::StartInNoFly(start));
        }
        if s.nodes[gi as usize].risk >= NO_FLY {
            return Err(DStarError::GoalInNoFly(goal));
        }
        s.set_start(si);
        s.last = si;
        s.goal = gi;
        s.initialize();
        Ok(s)
    }

    fn set_start(&mut self, i: u32) {
        self.start = i;
        (self.sx, self.sy) = self.xy(i as usize);
    }

    fn initialize(&mut self) {
        for n in &mut self.nodes {
            n.g = INF;
            n.rhs = INF;
            n.stamp = 0;
        }
        self.next_stamp = 1;
        self.queue.clear();
        self.km = 0.0;
        self.last = self.start;
        self.computed = false;
        let gi = self.goal as usize;
        self.nodes[gi].rhs = 0.0;
        let (gx, gy) = self.xy(gi);
        let k = self.key_at(gi, gx, gy);
        self.push(gi, k);
    }

    fn check(&self, c: Cell) -> Result<u32, DStarError> {
        if c.x >= self.width || c.y >= self.height {
            return Err(DStarError::Outside {
                cell: c,
                width: self.width,
                height: self.height,
            });
        }
        Ok(c.y * self.width + c.x)
    }

    #[inline(always)]
    fn xy(&self, i: usize) -> (usize, usize) {
        let y = self.div_w.div(i);
        (i - y * self.width as usize, y)
    }

    fn cell(&self, i: u32) -> Cell {
        let (x, y) = self.xy(i as usize);
        Cell::new(x as u32, y as u32)
    }

    pub fn start(&self) -> Cell {
        self.cell(self.start)
    }
    pub fn goal(&self) -> Cell {
        self.cell(self.goal)
    }
    /// The key modifier `k_m` (grows as the start moves).
    pub fn km(&self) -> f64 {
        self.km
    }
    /// `g` of a cell: its cost-to-goal as last made consistent (infinite if unknown).
    pub fn g_of(&self, c: Cell) -> f64 {
        self.nodes[(c.y * self.width + c.x) as usize].g
    }

    /// Bytes held by this search (per-cell records plus the queue's capacity).
    pub fn memory_bytes(&self) -> usize {
        self.nodes.capacity() * BYTES_PER_CELL
            + self.queue.capacity() * BYTES_PER_QUEUE_ENTRY
            + self.queue.fixed_bytes()
    }

    /// Number of live and stale entries in the queue.
    pub fn queue_len(&self) -> usize {
        self.queue.len()
    }

    /// `h` between two cells `(dx, dy)` apart.
    #[inline(always)]
    fn h_d(&self, dx: usize, dy: usize) -> f64 {
        let (dx, dy) = (dx as f64, dy as f64);
        let (lo, hi) = if dx < dy { (dx, dy) } else { (dy, dx) };
        self.h_floor * self.cs * (hi + (SQRT2 - 1.0) * lo)
    }

    fn h(&self, a: u32, b: u32) -> f64 {
        let (ax, ay) = self.xy(a as usize);
        let (bx, by) = self.xy(b as usize);
        self.h_d(ax.abs_diff(bx), ay.abs_diff(by))
    }

    /// The key of cell `i` at `(x, y)`.
    #[inline(always)]
    fn key_at(&self, i: usize, x: usize, y: usize) -> Key {
        let m = self.nodes[i].key_min();
        Key(
            m + self.h_d(x.abs_diff(self.sx), y.abs_diff(self.sy)) + self.km,
            m,
        )
    }

    #[inline(always)]
    fn push(&mut self, i: usize, key: Key) {
        if self.next_stamp == u32::MAX {
            self.renumber();
        }
        let st = self.next_stamp;
        self.next_stamp += 1;
        self.nodes[i].stamp = st;
        self.queue.push(Entry {
            key,
            idx: i as u32,
            stamp: st,
        });
    }

    /// Stamps wrapped (after ~4e9 queue operations): keep only live entries, restamp them.
    #[cold]
    fn renumber(&mut self) {
        let nodes = &self.nodes;
        let live = self
            .queue
            .take_all(|e| nodes[e.idx as usize].stamp == e.stamp);
        for n in &mut self.nodes {
            n.stamp = 0;
        }
        self.next_stamp = 1;
        let mut restamped = Vec::with_capacity(live.len());
        for mut e in live {
            e.stamp = self.next_stamp;
            self.next_stamp += 1;
            self.nodes[e.idx as usize].stamp = e.stamp;
            restamped.push(e);
        }
        self.queue.rebuild(restamped);
    }

    /// The live top of the queue (stale entries are dropped on the way).
    #[inline]
    fn top(&mut self) -> Option<Entry> {
        let nodes = &self.nodes;
        while let Some(e) = self
            .queue
            .peek_live(|e| nodes[e.idx as usize].stamp == e.stamp)
        {
            if self.nodes[e.idx as usize].stamp == e.stamp {
                return Some(e);
            }
            self.queue.pop();
        }
        None
    }

    /// The allowed moves between cell `i` at `(x, y)` and its neighbours, with their Eq. 9
    /// costs (the same expression as riskA*'s, so sums match bit for bit per edge; moves and
    /// costs are symmetric). None out of a no-fly cell; a diagonal needs both side cells
    /// flyable (no corner cutting).
    #[inline(always)]
    fn moves(&self, i: usize, x: usize, y: usize) -> Moves {
        let nodes = &self.nodes;
        let w = self.width as usize;
        let h = self.height as usize;
        let mut m = Moves {
            n: 0,
            to: [(0, 0, 0, 0.0); 8],
        };
        let ri = nodes[i].risk;
        if ri >= NO_FLY {
            return m;
        }
        let ri = ri as f64;
        let d_orth = self.cs;
        let d_diag = self.cs * SQRT2;
        let fe = x + 1 < w && nodes[i + 1].risk < NO_FLY;
        let fw = x > 0 && nodes[i - 1].risk < NO_FLY;
        let fs = y + 1 < h && nodes[i + w].risk < NO_FLY;
        let fnn = y > 0 && nodes[i - w].risk < NO_FLY;
        macro_rules! add {
            ($j:expr, $x:expr, $y:expr, $d:expr) => {{
                let j: usize = $j;
                m.to[m.n] = (j, $x, $y, 0.5 * (ri + nodes[j].risk as f64) * $d);
                m.n += 1;
            }};
        }
        if fe {
            add!(i + 1, x + 1, y, d_orth);
        }
        if fw {
            add!(i - 1, x - 1, y, d_orth);
        }
        if fs {
            add!(i + w, x, y + 1, d_orth);
            if fe && nodes[i + w + 1].risk < NO_FLY {
                add!(i + w + 1, x + 1, y + 1, d_diag);
            }
            if fw && nodes[i + w - 1].risk < NO_FLY {
                add!(i + w - 1, x - 1, y + 1, d_diag);
            }
        }
        if fnn {
            add!(i - w, x, y - 1, d_orth);
            if fe && nodes[i - w + 1].risk < NO_FLY {
                add!(i - w + 1, x + 1, y - 1, d_diag);
            }
            if fw && nodes[i - w - 1].risk < NO_FLY {
                add!(i - w - 1, x - 1, y - 1, d_diag);
            }
        }
        m
    }

    /// `min over successors s' of c(i, s') + g(s')`.
    #[inline]
    fn best_rhs(&self, i: usize, x: usize, y: usize) -> f64 {
        let m = self.moves(i, x, y);
        let mut best = INF;
        for &(j, _, _, c) in &m.to[..m.n] {
            let v = c + self.nodes[j].g;
            if v < best {
                best = v;
            }
        }
        best
    }

    #[inline]
    fn update_vertex(&mut self, i: usize, x: usize, y: usize) {
        let n = self.nodes[i];
        if n.g != n.rhs {
            // Insert or update (lazy: a new entry with a new stamp supersedes the old one).
            let k = self.key_at(i, x, y);
            self.push(i, k);
        } else if n.stamp != 0 {
            self.nodes[i].stamp = 0;
        }
    }

    /// UpdateVertex after `rhs(i)` changed, `m_old` being `min(g, rhs)` before the change.
    /// A queued vertex whose `min(g, rhs)` did not change (an under-consistent one whose `rhs`
    /// moved above its `g`) keeps its entry: that key was computed from the same `min(g,
    /// rhs)` and an older or equal `h + k_m`, so it is still a lower bound of the current
    /// key, which is all D* Lite asks of a queued key (a popped entry whose key is too low is
    /// re-keyed). This saves a push per such update.
    #[inline(always)]
    fn update_vertex_from(&mut self, i: usize, x: usize, y: usize, m_old: f64) {
        let n = self.nodes[i];
        if n.g != n.rhs {
            if n.stamp != 0 && n.key_min() == m_old {
                return;
            }
            let k = self.key_at(i, x, y);
            self.push(i, k);
        } else if n.stamp != 0 {
            self.nodes[i].stamp = 0;
        }
    }

    /// Keeps the heuristic's weight a lower bound of the snapshot's flyable risk-costs after
    /// a change whose smallest new value is `lowest`. If the weight has to fall, every queued
    /// key is recomputed with it (and `k_m` restarts at 0): the old keys would overestimate,
    /// while `g` and `rhs`, costs to the goal, hold whatever the heuristic. Call it after the
    /// new values are in the snapshot and before any vertex is updated.
    fn lower_weight(&mut self, lowest: f32) {
        if lowest >= NO_FLY {
            return;
        }
        let w = heuristic_weight(lowest as f64);
        if w >= self.h_floor {
            return;
        }
        self.h_floor = w;
        self.km = 0.0;
        self.last = self.start;
        let nodes = &self.nodes;
        let mut live = self
            .queue
            .take_all(|e| nodes[e.idx as usize].stamp == e.stamp);
        for e in &mut live {
            let i = e.idx as usize;
            let (x, y) = self.xy(i);
            e.key = self.key_at(i, x, y);
        }
        self.queue.rebuild(live);
    }

    /// Moves the start (the UAV's cell). Adds `h(s_last, s_start)` to `k_m` at once so that
    /// every key already queued stays a lower bound.
    pub fn move_start(&mut self, cell: Cell) -> Result<(), DStarError> {
        let i = self.check(cell)?;
        if self.nodes[i as usize].risk >= NO_FLY {
            return Err(DStarError::StartInNoFly(cell));
        }
        if i != self.start {
            self.km += self.h(self.last, i);
            self.last = i;
            self.set_start(i);
        }
        Ok(())
    }

    /// Takes the new values of `changed` cells from `new_grid` and repairs the affected
    /// vertices (each changed cell and its 8 neighbours: a cell's risk enters all its edges,
    /// and as a side cell it can block its neighbours' diagonals). Cells not listed are not
    /// read. Call [`move_start`](Self::move_start) first when the UAV has moved.
    ///
    /// A changed cell whose new value is below the heuristic's weight lowers the weight, and
    /// the queue is re-keyed with it (not a restart; see the module docs).
    pub fn update_cells(
        &mut self,
        changed: &[Cell],
        new_grid: &RiskGrid,
    ) -> Result<(), DStarError> {
        if new_grid.width() != self.width || new_grid.height() != self.height {
            return Err(DStarError::SizeMismatch {
                want_w: self.width,
                want_h: self.height,
                got_w: new_grid.width(),
                got_h: new_grid.height(),
            });
        }
        let vals = new_grid.values();
        let mut touched: Vec<usize> = Vec::with_capacity(changed.len());
        let mut lowest = NO_FLY;
        // Every cell is checked before any is written: an error leaves the search untouched.
        for &c in changed {
            self.check(c)?;
        }
        for &c in changed {
            let i = self.check(c)? as usize;
            if self.nodes[i].risk != vals[i] {
                self.nodes[i].risk = vals[i];
                lowest = lowest.min(vals[i]);
                touched.push(i);
            }
        }
        if touched.is_empty() {
            return Ok(());
        }
        self.lower_weight(lowest);
        self.computed = false;
        // All new values are in before any rhs is recomputed.
        let (w, h) = (self.width as usize, self.height as usize);
        let mut affected: Vec<usize> = Vec::with_capacity(touched.len() * 9);
        for &i in &touched {
            let (x, y) = self.xy(i);
            for ny in y.saturating_sub(1)..=(y + 1).min(h - 1) {
                for nx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                    affected.push(ny * w + nx);
                }
            }
        }
        affected.sort_unstable();
        affected.dedup();
        let gi = self.goal as usize;
        for i in affected {
            let (x, y) = self.xy(i);
            let n = self.nodes[i];
            if i != gi {
                self.nodes[i].rhs = self.best_rhs(i, x, y);
            }
            self.update_vertex_from(i, x, y, n.key_min());
        }
        Ok(())
    }

    /// Compares a rectangle of `new_grid` (inclusive bounds) with the search's snapshot and
    /// repairs the cells that differ: the convenient form of
    /// [`update_cells`](Self::update_cells) when the change is known only as a bounding box
    /// (e.g. [`crate::DiffMap::bbox`]).
    pub fn update_rect(
        &mut self,
        new_grid: &RiskGrid,
        x0: u32,
        y0: u32,
        x1: u32,
        y1: u32,
    ) -> Result<(), DStarError> {
        if new_grid.width() != self.width || new_grid.height() != self.height {
            return Err(DStarError::SizeMismatch {
                want_w: self.width,
                want_h: self.height,
                got_w: new_grid.width(),
                got_h: new_grid.height(),
            });
        }
        let vals = new_grid.values();
        let x1 = x1.min(self.width - 1);
        let y1 = y1.min(self.height - 1);
        if x0 > x1 || y0 > y1 {
            return Ok(());
        }
        // What `update_cells` does with the rectangle's differing cells, without the cell
        // list and its sort: take the new values, then visit the rectangle grown by one cell
        // in row-major order (ascending index, the order `update_cells` sorts into) and repair
        // every cell with a changed cell among itself and its 8 neighbours. Only the changed
        // cells' bounding box is visited (the service passes the whole map).
        let (w, h) = (self.width as usize, self.height as usize);
        let (x0, y0, x1, y1) = (x0 as usize, y0 as usize, x1 as usize, y1 as usize);
        let pw = x1 - x0 + 1;
        let mut mask = vec![false; pw * (y1 - y0 + 1)];
        let (mut bx0, mut by0, mut bx1, mut by1) = (usize::MAX, usize::MAX, 0, 0);
        let mut lowest = NO_FLY;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let i = y * w + x;
                if self.nodes[i].risk != vals[i] {
                    self.nodes[i].risk = vals[i];
                    lowest = lowest.min(vals[i]);
                    mask[(y - y0) * pw + (x - x0)] = true;
                    (bx0, by0, bx1, by1) = (bx0.min(x), by0.min(y), bx1.max(x), by1.max(y));
                }
            }
        }
        if bx0 == usize::MAX {
            return Ok(());
        }
        self.lower_weight(lowest);
        self.computed = false;
        let changed_at = |x: usize, y: usize| {
            (x0..=x1).contains(&x) && (y0..=y1).contains(&y) && mask[(y - y0) * pw + (x - x0)]
        };
        let gi = self.goal as usize;
        for y in by0.saturating_sub(1)..=(by1 + 1).min(h - 1) {
            for x in bx0.saturating_sub(1)..=(bx1 + 1).min(w - 1) {
                let near = (y.saturating_sub(1)..=(y + 1).min(h - 1)).any(|ny| {
                    (x.saturating_sub(1)..=(x + 1).min(w - 1)).any(|nx| changed_at(nx, ny))
                });
                if !near {
                    continue;
                }
                let i = y * w + x;
                let n = self.nodes[i];
                if i != gi {
                    self.nodes[i].rhs = self.best_rhs(i, x, y);
                }
                self.update_vertex_from(i, x, y, n.key_min());
            }
        }
        Ok(())
    }

    /// ComputeShortestPath of the optimized D* Lite. Stops early (leaving a state that a later
    /// call resumes) when the budget runs out.
    pub fn compute_shortest_path(
        &mut self,
        budget: &Budget<'_>,
    ) -> Result<ComputeStats, DStarError> {
        let si = self.start as usize;
        let gi = self.goal as usize;
        let mut stats = ComputeStats::default();
        let mut until_check = budget.check_every.max(1);
        {
            let nodes = &self.nodes;
            self.queue
                .rebase(|e| nodes[e.idx as usize].stamp == e.stamp);
        }
        while let Some(top) = self.top() {
            // key(s_start): h(s_start, s_start) = 0. A deferred rhs(s_start) is derived
            // here: the stop test needs it.
            if self.nodes[si].rhs_unknown() {
                let (x, y) = (self.sx, self.sy);
                self.nodes[si].rhs = self.best_rhs(si, x, y);
                if self.nodes[si].rhs == self.nodes[si].g {
                    self.nodes[si].stamp = 0;
                    continue;
                }
            }
            let sn = self.nodes[si];
            let ms = sn.g.min(sn.rhs);
            let k_start = Key(ms + self.km, ms);
            if !(top.key.lt(&k_start) || sn.rhs > sn.g) {
                break;
            }
            stats.expanded += 1;
            if stats.expanded > budget.max_expansions {
                return Err(DStarError::BudgetExhausted {
                    expanded: stats.expanded - 1,
                });
            }
            until_check -= 1;
            if until_check == 0 {
                until_check = budget.check_every.max(1);
                if let Some(stop) = budget.should_stop
                    && stop()
                {
                    return Err(DStarError::Cancelled {
                        expanded: stats.expanded,
                    });
                }
            }
            let u = top.idx as usize;
            let (ux, uy) = self.xy(u);
            let k_new = self.key_at(u, ux, uy);
            self.queue.pop();
            if top.key.lt(&k_new) {
                self.push(u, k_new);
                continue;
            }
            let m = self.moves(u, ux, uy);
            let mut nu = self.nodes[u];
            if nu.rhs_unknown() {
                // Deferred: derive rhs(u) now, from its successors' current g. Its entry's
                // key came from a lower bound: if the exact key is higher, re-queue u with it.
                let mut best = INF;
                for &(j, _, _, c) in &m.to[..m.n] {
                    let v = c + self.nodes[j].g;
                    if v < best {
                        best = v;
                    }
                }
                nu.rhs = best;
                self.nodes[u].rhs = best;
                let k_exact = self.key_at(u, ux, uy);
                if top.key.lt(&k_exact) {
                    self.push(u, k_exact);
                    continue;
                }
            }
            if nu.g > nu.rhs {
                // Over-consistent: settle it and relax its predecessors.
                let gu = nu.rhs;
                self.nodes[u].g = gu;
                self.nodes[u].stamp = 0;
                for &(s, sx, sy, c) in &m.to[..m.n] {
                    // Only a lowered rhs changes s: an unchanged vertex keeps its queue entry
                    // (still a lower bound), so no duplicate is pushed. A deferred rhs(s) is
                    // at least its bound: it is known again only if the new value is below
                    // the bound, and then it is that value; otherwise the bound still holds.
                    let v = c + gu;
                    let ns = self.nodes[s];
                    let r = ns.rhs.abs();
                    if s != gi && v < r {
                        self.nodes[s].rhs = v;
                        self.update_vertex_from(s, sx, sy, ns.g.min(r));
                    }
                }
            } else if nu.g < nu.rhs {
                // Under-consistent: raise it, and re-derive every vertex that relied on it.
                let g_old = nu.g;
                self.nodes[u].g = INF;
                self.nodes[u].stamp = 0;
                for &(s, sx, sy, c) in &m.to[..m.n] {
                    // rhs(s) is a minimum, so `>=` holds exactly when u supplied it; other
                    // vertices did not change and keep their queue state. A deferred rhs(s)
                    // (negative) fails the test: it will be derived from the g of that time.
                    let ns = self.nodes[s];
                    if s != gi && ns.rhs >= c + g_old {
                        // rhs(s) only rises (u's g went up, no other successor of s changed):
                        // defer its derivation until s is popped (or its rhs is needed), with
                        // the old value as its bound, so that it is derived once, after the
                        // raise wave has passed its other successors, instead of once per
                        // raised neighbour it relied on. s's key, from min(g, bound), is
                        // unchanged: a lower bound of its new key, which the pop checks.
                        let m_old = ns.g.min(ns.rhs);
                        if m_old < INF {
                            self.nodes[s].rhs = -ns.rhs;
                            self.update_vertex_from(s, sx, sy, m_old);
                        }
                    }
                }
                // rhs(u) is a minimum over u's successors, none of which changed: only its
                // queue state does (Fig. 4 re-derives rhs(u) only when it came through u
                // itself, which a vertex never does).
                self.update_vertex(u, ux, uy);
            } else {
                // A deferred rhs that turned out equal to g: consistent, nothing to do.
                self.nodes[u].stamp = 0;
            }
        }
        self.computed = true;
        Ok(stats)
    }

    /// The current shortest path from the start to the goal, following
    /// `argmin c(s, s') + g(s')` (ties: lower risk, then lower index).
    pub fn path(&self) -> Result<GridPath, DStarError> {
        if !self.computed {
            return Err(DStarError::NotComputed);
        }
        let (start, goal) = (self.start(), self.goal());
        let si = self.start as usize;
        let gi = self.goal as usize;
        let sn = self.nodes[si];
        if sn.key_min() == INF {
            return Err(DStarError::NoPath { start, goal });
        }
        let mut cells = vec![start];
        let mut cost = 0.0;
        let mut length_m = 0.0;
        let mut cur = si;
        let (mut cx, mut cy) = (self.sx, self.sy);
        let n = self.nodes.len();
        while cur != gi {
            // (value, risk, index, x, y, edge cost)
            let mut best = (INF, f32::INFINITY, usize::MAX, 0, 0, 0.0);
            let m = self.moves(cur, cx, cy);
            for &(j, jx, jy, c) in &m.to[..m.n] {
                let v = c + self.nodes[j].g;
                let r = self.nodes[j].risk;
                if v < best.0 || (v == best.0 && (r < best.1 || (r == best.1 && j < best.2))) {
                    best = (v, r, j, jx, jy, c);
                }
            }
            if best.0 == INF || cells.len() > n {
                return Err(DStarError::NoPath { start, goal });
            }
            let diagonal = best.3 != cx && best.4 != cy;
            cur = best.2;
            (cx, cy) = (best.3, best.4);
            cost += best.5;
            length_m += if diagonal { self.cs * SQRT2 } else { self.cs };
            cells.push(Cell::new(cx as u32, cy as u32));
        }
        Ok(GridPath {
            cells,
            cost,
            length_m,
            expanded: 0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::search::{PlanOptions, plan};

    fn optimal(g: &RiskGrid, s: Cell, t: Cell) -> Option<f64> {
        plan(g, s, t, &PlanOptions::riskastar(1.0), &Budget::unlimited())
            .ok()
            .map(|p| p.cost)
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-9 * a.abs().max(1.0)
    }

    /// Checks the search's path from its start against riskA*'s optimum on `g` (or that
    /// neither finds one), then moves the start up to `max_adv - 1` cells along the path.
    fn check_and_advance(
        d: &mut DStarLite,
        g: &RiskGrid,
        goal: Cell,
        rng: &mut crate::rng::SplitMix64,
        max_adv: usize,
        what: &str,
    ) {
        match (d.path(), optimal(g, d.start(), goal)) {
            (Ok(p), Some(c)) => {
                assert!(close(p.cost, c), "{what}: {} vs {c}", p.cost);
                crate::path::validate_grid_path(g, &p.cells).unwrap();
                let adv = rng.below(p.cells.len().min(max_adv) as u64) as usize;
                d.move_start(p.cells[adv]).unwrap();
            }
            (Err(DStarError::NoPath { .. }), None) => {}
            other => panic!("{what}: {other:?}"),
        }
    }

    /// `update_rect` (a mask over the rectangle, no cell list) leaves exactly the state that
    /// `update_cells` with the rectangle's differing cells leaves, and both repair alike.
    #[test]
    fn update_rect_equals_update_cells() {
        let (w, h) = (48u32, 36u32);
        let mut rng = crate::rng::SplitMix64::new(21);
        for trial in 0..60 {
            let vals: Vec<f32> = (0..w * h)
                .map(|_| {
                    if rng.below(10) == 0 {
                        1.0
                    } else {
                        rng.range_f64(0.0, 0.8) as f32
                    }
                })
                .collect();
            let g0 = RiskGrid::new(w, h, 5.0, 0.01, vals).unwrap();
            let (start, goal) = (Cell::new(0, 0), Cell::new(w - 1, h - 1));
            let mut g0 = g0;
            g0.set(start, 0.2).unwrap();
            g0.set(goal, 0.2).unwrap();
            let mut a = DStarLite::new(&g0, start, goal).unwrap();
            if a.compute_shortest_path(&Budget::unlimited()).is_err() {
                continue;
            }
            let mut b = a.clone();
            let mut g1 = g0.clone();
            let (x0, y0) = (rng.below(w as u64) as u32, rng.below(h as u64) as u32);
            let (x1, y1) = (
                (x0 + rng.below(15) as u32).min(w - 1),
                (y0 + rng.below(15) as u32).min(h - 1),
            );
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let c = Cell::new(x, y);
                    if c != start && c != goal && rng.below(3) > 0 {
                        let v = if rng.below(4) == 0 {
                            1.0
                        } else {
                            rng.range_f64(0.0, 0.9)
                        };
                        g1.set(c, v as f32).unwrap();
                    }
                }
            }
            let changed: Vec<Cell> = (y0..=y1)
                .flat_map(|y| (x0..=x1).map(move |x| Cell::new(x, y)))
                .filter(|&c| g0.risk(c) != g1.risk(c))
                .collect();
            // Sometimes the whole map, as the service passes it.
            if trial % 3 == 0 {
                a.update_rect(&g1, 0, 0, w - 1, h - 1).unwrap();
            } else {
                a.update_rect(&g1, x0, y0, x1, y1).unwrap();
            }
            b.update_cells(&changed, &g1).unwrap();
            let bits = |d: &DStarLite| -> Vec<(u64, u64, u32, u32)> {
                d.nodes
                    .iter()
                    .map(|n| (n.g.to_bits(), n.rhs.to_bits(), n.risk.to_bits(), n.stamp))
                    .collect()
            };
            assert!(bits(&a) == bits(&b), "trial {trial}: states differ");
            assert_eq!(a.queue_len(), b.queue_len(), "trial {trial}");
            let sa = a.compute_shortest_path(&Budget::unlimited());
            let sb = b.compute_shortest_path(&Budget::unlimited());
            assert_eq!(sa, sb, "trial {trial}");
            if sa.is_ok() {
                let cells = |d: &DStarLite| d.path().map(|p| p.cells);
                assert_eq!(cells(&a), cells(&b), "trial {trial}");
            }
        }
    }

    /// Maps where most cells sit at the `r_min` floor (the built-in city's streets): the
    /// floor is stored as f32 (0.01 -> 0.0099999998), and a heuristic built on the f64 value
    /// overestimated by an ulp. Repaired searches then left stale chains that the path
    /// extraction circled in (about 10% of the campaign's trials on the city).
    #[test]
    fn repairs_on_a_map_at_the_risk_floor_find_the_optimal_path() {
        let (w, h) = (60u32, 40u32);
        let mut rng = crate::rng::SplitMix64::new(11);
        let base: Vec<f32> = (0..w * h)
            .map(|_| if rng.below(5) == 0 { 0.3 } else { 0.0 })
            .collect();
        let g0 = RiskGrid::new(w, h, 5.0, 0.01, base).unwrap();
        for trial in 0..40u32 {
            let start = Cell::new(1, 1 + trial % 30);
            let goal = Cell::new(58, 38 - trial % 25);
            let mut d = DStarLite::new(&g0, start, goal).unwrap();
            d.compute_shortest_path(&Budget::unlimited()).unwrap();
            let mut g1 = g0.clone();
            let x = 20 + (trial % 20);
            let mut changed = Vec::new();
            for y in 5..35 {
                if y != 10 + trial % 20 {
                    g1.set(Cell::new(x, y), 1.0).unwrap();
                    changed.push(Cell::new(x, y));
                }
            }
            let pos = Cell::new(5, start.y);
            d.move_start(pos).unwrap();
            d.update_cells(&changed, &g1).unwrap();
            d.compute_shortest_path(&Budget::unlimited()).unwrap();
            let want = optimal(&g1, pos, goal).unwrap();
            let got = d.path().unwrap_or_else(|e| panic!("trial {trial}: {e}"));
            crate::path::validate_grid_path(&g1, &got.cells).unwrap();
            assert!(
                close(got.cost, want),
                "trial {trial}: {} vs {want}",
                got.cost
            );
        }
    }

    #[test]
    fn first_search_matches_riskastar() {
        let mut v = vec![0.2f32; 12 * 9];
        for y in 1..8 {
            v[y * 12 + 6] = 1.0;
        }
        v[4 * 12 + 3] = 0.9;
        let g = RiskGrid::new(12, 9, 5.0, 0.01, v).unwrap();
        let (s, t) = (Cell::new(1, 4), Cell::new(10, 5));
        let mut d = DStarLite::new(&g, s, t).unwrap();
        assert_eq!(d.path(), Err(DStarError::NotComputed));
        d.compute_shortest_path(&Budget::unlimited()).unwrap();
        let p = d.path().unwrap();
        assert!(close(p.cost, optimal(&g, s, t).unwrap()), "{}", p.cost);
        assert_eq!(GridPath::from_cells(&g, p.cells.clone()).cells, p.cells);
        crate::path::validate_grid_path(&g, &p.cells).unwrap();
    }

    #[test]
    fn repair_after_blocking_and_moving() {
        let g0 = RiskGrid::uniform(20, 20, 1.0, 0.3).unwrap();
        let (s, t) = (Cell::new(0, 10), Cell::new(19, 10));
        let mut d = DStarLite::new(&g0, s, t).unwrap();
        d.compute_shortest_path(&Budget::unlimited()).unwrap();
        let p0 = d.path().unwrap();
        // Fly three cells, then a wall appears across the way with one gap at the top.
        let pos = p0.cells[3];
        let mut g1 = g0.clone();
        let mut changed = Vec::new();
        for y in 1..20 {
            g1.set(Cell::new(10, y), 1.0).unwrap();
            changed.push(Cell::new(10, y));
        }
        d.move_start(pos).unwrap();
        assert!(d.km() > 0.0);
        d.update_cells(&changed, &g1).unwrap();
        let st = d.compute_shortest_path(&Budget::unlimited()).unwrap();
        assert!(st.expanded > 0);
        let p1 = d.path().unwrap();
        assert_eq!(p1.cells[0], pos);
        assert!(p1.cells.contains(&Cell::new(10, 0)));
        assert!(close(p1.cost, optimal(&g1, pos, t).unwrap()));
        // Close the gap: no path at all.
        let mut g2 = g1.clone();
        g2.set(Cell::new(10, 0), 1.0).unwrap();
        d.update_rect(&g2, 0, 0, 19, 19).unwrap();
        d.compute_shortest_path(&Budget::unlimited()).unwrap();
        assert!(matches!(d.path(), Err(DStarError::NoPath { .. })));
    }

    #[test]
    fn budget_interrupts_and_resumes() {
        let g = RiskGrid::uniform(40, 40, 1.0, 0.5).unwrap();
        let (s, t) = (Cell::new(0, 0), Cell::new(39, 39));
        let mut d = DStarLite::new(&g, s, t).unwrap();
        assert!(matches!(
            d.compute_shortest_path(&Budget::expansions(5)),
            Err(DStarError::BudgetExhausted { expanded: 5 })
        ));
        d.compute_shortest_path(&Budget::unlimited()).unwrap();
        assert!(close(d.path().unwrap().cost, optimal(&g, s, t).unwrap()));
        assert_eq!(BYTES_PER_CELL, 24);
        assert_eq!(BYTES_PER_QUEUE_ENTRY, 24);
        assert!(d.memory_bytes() >= 40 * 40 * BYTES_PER_CELL);
    }

    /// The bucket queue pops exactly what a binary heap in the same order pops, with keys
    /// that mostly rise (as within one search), jump far ahead (raised vertices), or fall
    /// below the current bucket (between searches), with and without a rebase.
    #[test]
    fn key_queue_pops_exactly_like_a_binary_heap() {
        let mut rng = crate::rng::SplitMix64::new(3);
        for trial in 0..200 {
            let spread = [0.01, 1.0, 7.1, 300.0][trial % 4];
            let mut q = KeyQueue::new(spread);
            let mut h: BinaryHeap<Entry> = BinaryHeap::new();
            let mut last = 0.0f64;
            for step in 0..4000u32 {
                let op = rng.below(10);
                if op < 6 {
                    let k1 = match rng.below(8) {
                        0 => last + rng.range_f64(0.0, 50.0 * spread),
                        1 => (last - rng.range_f64(0.0, 5.0 * spread)).max(0.0),
                        _ => last + (rng.range_f64(0.0, spread) * 16.0).floor() / 16.0,
                    };
                    let k2 = (rng.range_f64(0.0, k1.max(1e-3)) * 4.0).floor() / 4.0;
                    let e = Entry {
                        key: Key(k1, k2),
                        // Unique ranks: equal ones could pop in either order from either
                        // queue, and the stamps (stale or live) would then differ.
                        idx: step,
                        stamp: rng.below(1000) as u32,
                    };
                    q.push(e);
                    h.push(e);
                } else if op < 9 {
                    let a = q.peek().map(|e| e.rank());
                    let b = h.peek().map(|e| e.rank());
                    assert_eq!(a, b, "trial {trial} step {step}");
                    if a.is_some() {
                        q.pop();
                        last = h.pop().unwrap().key.0;
                    }
                } else {
                    // Drop about a third of the entries as stale, as a rebase does.
                    let live = |e: &Entry| !e.stamp.is_multiple_of(3);
                    q.rebase(live);
                    if rng.below(4) == 0 {
                        let all = q.take_all(live);
                        q.rebuild(all);
                    }
                    h = h.into_iter().filter(live).collect();
                    // A rebase keeps stale entries when nothing sat below `cur`: compare
                    // the live ones only from here.
                    let mut qa = q.take_all(live);
                    qa.sort_by_key(|e| e.rank());
                    let mut ha: Vec<Entry> = h.iter().copied().collect();
                    ha.sort_by_key(|e| e.rank());
                    assert_eq!(
                        qa.iter().map(Entry::rank).collect::<Vec<_>>(),
                        ha.iter().map(Entry::rank).collect::<Vec<_>>()
                    );
                    q.rebuild(qa);
                }
            }
            while let Some(b) = h.pop() {
                assert_eq!(q.peek().map(|e| e.rank()), Some(b.rank()));
                q.pop();
            }
            assert!(q.peek().is_none());
            assert_eq!(q.len(), 0);
        }
    }

    /// Many repairs of one search (moving start, increases, no-fly blocks, drops), each
    /// checked against a full riskA* on the new map.
    #[test]
    fn long_runs_of_repairs_stay_optimal() {
        let mut rng = crate::rng::SplitMix64::new(21);
        for run in 0..12u32 {
            let (w, h) = (70u32, 50u32);
            let v: Vec<f32> = (0..w * h)
                .map(|_| match rng.below(10) {
                    0 => 1.0,
                    1 | 2 => 0.0,
                    _ => rng.range_f64(0.02, 0.9) as f32,
                })
                .collect();
            let mut g = RiskGrid::new(w, h, 5.0, 0.01, v).unwrap();
            let free = |g: &RiskGrid, rng: &mut crate::rng::SplitMix64| loop {
                let c = Cell::new(rng.below(w as u64) as u32, rng.below(h as u64) as u32);
                if !g.is_no_fly(c) {
                    break c;
                }
            };
            let start = free(&g, &mut rng);
            let goal = free(&g, &mut rng);
            let mut d = DStarLite::new(&g, start, goal).unwrap();
            d.compute_shortest_path(&Budget::unlimited()).unwrap();
            for step in 0..15 {
                check_and_advance(
                    &mut d,
                    &g,
                    goal,
                    &mut rng,
                    10,
                    &format!("run {run} step {step}"),
                );
                let here = d.start();
                let (cx, cy) = (rng.below(w as u64) as u32, rng.below(h as u64) as u32);
                let r = 1 + rng.below(6) as u32;
                let kind = rng.below(3);
                let mut changed = Vec::new();
                for y in cy.saturating_sub(r)..=(cy + r).min(h - 1) {
                    for x in cx.saturating_sub(r)..=(cx + r).min(w - 1) {
                        let c = Cell::new(x, y);
                        if c == here || c == goal {
                            continue;
                        }
                        let old = g.risk(c) as f32;
                        let new = match kind {
                            0 => 1.0,
                            1 if old < 1.0 => (old + 0.5).min(0.95),
                            _ if old < 1.0 => old * 0.2,
                            _ => old,
                        };
                        g.set(c, new).unwrap();
                        changed.push(c);
                    }
                }
                d.update_cells(&changed, &g).unwrap();
                d.compute_shortest_path(&Budget::unlimited()).unwrap();
            }
        }
    }

    /// D* Lite's queue invariant: every inconsistent vertex (a deferred `rhs` counts as one)
    /// has a live entry whose key is at most its current key (to a rounding error: `k_m`
    /// sums in floating point). Returns the number of live entries.
    fn assert_queue_covers_inconsistent(d: &DStarLite, what: &str) -> usize {
        let q = &d.queue;
        let live: std::collections::HashMap<u32, Key> = q
            .now
            .iter()
            .chain(&q.low)
            .chain(q.ring.iter().flatten())
            .chain(q.far.iter())
            .filter(|e| d.nodes[e.idx as usize].stamp == e.stamp)
            .map(|e| (e.idx, e.key))
            .collect();
        for (i, n) in d.nodes.iter().enumerate() {
            if n.g == n.rhs {
                continue;
            }
            let key = live
                .get(&(i as u32))
                .unwrap_or_else(|| panic!("{what}: inconsistent vertex {i} is not queued"));
            let (x, y) = d.xy(i);
            let now = d.key_at(i, x, y);
            assert!(
                key.0 <= now.0 + 1e-9 * now.0.max(1.0),
                "{what}: vertex {i} queued with k1 {} above its key {}",
                key.0,
                now.0
            );
        }
        live.len()
    }

    /// Drops below the heuristic's weight: the weight falls and the queue is re-keyed (no
    /// restart), and every repair stays optimal. The cells start at 0.3 or more, so the
    /// weight starts well above the 0.01 floor and falls in several steps; some repairs go
    /// through `update_rect`, some through `update_cells`, and the start moves in between.
    #[test]
    fn falling_weight_rekeys_and_stays_optimal() {
        let mut rng = crate::rng::SplitMix64::new(33);
        let mut falls = 0;
        let mut rekeyed_nonempty = 0;
        for run in 0..16u32 {
            let (w, h) = (64u32, 48u32);
            let v: Vec<f32> = (0..w * h)
                .map(|_| {
                    if rng.below(12) == 0 {
                        1.0
                    } else {
                        rng.range_f64(0.3, 0.9) as f32
                    }
                })
                .collect();
            let mut g = RiskGrid::new(w, h, 5.0, 0.01, v).unwrap();
            let free = |g: &RiskGrid, rng: &mut crate::rng::SplitMix64| loop {
                let c = Cell::new(rng.below(w as u64) as u32, rng.below(h as u64) as u32);
                if !g.is_no_fly(c) {
                    break c;
                }
            };
            let start = free(&g, &mut rng);
            let goal = free(&g, &mut rng);
            let mut d = DStarLite::new(&g, start, goal).unwrap();
            assert!(d.h_floor > 0.29 && d.h_floor <= g.min_flyable_risk());
            d.compute_shortest_path(&Budget::unlimited()).unwrap();
            for step in 0..12 {
                check_and_advance(
                    &mut d,
                    &g,
                    goal,
                    &mut rng,
                    8,
                    &format!("run {run} step {step}"),
                );
                let here = d.start();
                let (cx, cy) = (rng.below(w as u64) as u32, rng.below(h as u64) as u32);
                let r = 1 + rng.below(5) as u32;
                let kind = rng.below(3);
                let (x0, y0) = (cx.saturating_sub(r), cy.saturating_sub(r));
                let (x1, y1) = ((cx + r).min(w - 1), (cy + r).min(h - 1));
                let mut changed = Vec::new();
                for y in y0..=y1 {
                    for x in x0..=x1 {
                        let c = Cell::new(x, y);
                        if c == here || c == goal {
                            continue;
                        }
                        let old = g.risk(c) as f32;
                        let new = match kind {
                            0 => 1.0,
                            1 if old < 1.0 => (old + 0.4).min(0.95),
                            _ if old < 1.0 => old * 0.45,
                            _ => old,
                        };
                        g.set(c, new).unwrap();
                        changed.push(c);
                    }
                }
                let before = d.h_floor;
                let queued = d.queue_len();
                if step % 2 == 0 {
                    d.update_rect(&g, x0, y0, x1, y1).unwrap();
                } else {
                    d.update_cells(&changed, &g).unwrap();
                }
                let live = assert_queue_covers_inconsistent(&d, &format!("run {run} step {step}"));
                if d.h_floor < before {
                    falls += 1;
                    rekeyed_nonempty += (queued > 0 && live > 0) as u32;
                }
                // The weight stays a lower bound of every flyable cell.
                let min = g
                    .values()
                    .iter()
                    .filter(|&&v| v < NO_FLY)
                    .fold(f32::MAX, |m, &v| m.min(v));
                assert!(d.h_floor <= min as f64, "run {run} step {step}");
                d.compute_shortest_path(&Budget::unlimited()).unwrap();
            }
        }
        assert!(falls >= 20, "the weight fell only {falls} times");
        assert!(
            rekeyed_nonempty >= 10,
            "{rekeyed_nonempty} re-keys of a non-empty queue"
        );
    }

    /// A drop far below the weight, beside a search whose heuristic was exact (uniform risk):
    /// the first search is a thin band along the straight line, and the cheap detour through
    /// the dropped strip is found only if the band's queued keys, computed with the old
    /// weight, are recomputed with the new one (without it the repair stops at once with the
    /// old, now far dearer path).
    #[test]
    fn a_drop_beside_the_line_is_found_through_the_rekeyed_frontier() {
        let (w, h) = (80u32, 20u32);
        let g0 = RiskGrid::new(w, h, 5.0, 0.01, vec![0.5; (w * h) as usize]).unwrap();
        let (start, goal) = (Cell::new(2, 12), Cell::new(77, 12));
        let mut d = DStarLite::new(&g0, start, goal).unwrap();
        d.compute_shortest_path(&Budget::unlimited()).unwrap();
        let old = d.path().unwrap().cost;
        let mut g1 = g0.clone();
        for y in 0..4 {
            for x in 6..74 {
                g1.set(Cell::new(x, y), 0.02).unwrap();
            }
        }
        d.update_rect(&g1, 6, 0, 73, 3).unwrap();
        assert!(d.h_floor < 0.021, "weight {}", d.h_floor);
        d.compute_shortest_path(&Budget::unlimited()).unwrap();
        let want = optimal(&g1, start, goal).unwrap();
        let got = d.path().unwrap();
        assert!(
            want < 0.5 * old,
            "the detour is the point of this test: {want} vs {old}"
        );
        assert!(close(got.cost, want), "{} vs {want}", got.cost);
    }
}
