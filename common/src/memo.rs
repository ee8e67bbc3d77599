//! Work that the repairs of one map change can share (an addition to the paper).
//!
//! Risk-aware paths funnel: riskA* sends every UAV of a city over the same low-risk streets,
//! so a change that crosses many paths usually crosses them at the same few cells. Borderland
//! then runs, UAV after UAV, the same local searches between the same cells in the same
//! region, and post-optimizes the same chains; the smoother then solves the same Dubins legs
//! between the same poses and checks them against the same cells. All of these are pure
//! functions of the map and of their inputs, so one map change can run each of them once and
//! hand the answer to every repair that asks the same question ([`RepairMemo`]).
//!
//! The curve a UAV is sent is still checked on its own before it is published (the
//! planner's last check does not go through the memo), so a wrong entry could not put an
//! unsafe curve in the air.
//!
//! The keys are the inputs themselves, compared exactly (cells, the bits of every number,
//! the definition of the cells a search may use), never a hash of them: a shared answer is
//! the answer the repair would have computed. A memo belongs to one grid's contents (its
//! [`RiskGrid::stamp`]); it is created for one map change and dropped after it, and a repair
//! ignores a memo made for another grid, or for this grid before a write.
//!
//! One difference remains: an answer taken from the memo does not run the search again, so a
//! repair whose deadline (`Budget::should_stop`) would have cancelled that search gets the
//! answer instead. Expansion budgets are respected exactly.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use crate::delta::DiffMap;
use crate::dubins::{DubinsError, DubinsPath, Pose};
use crate::grid::{Cell, Point, RiskGrid};
use crate::path::Polyline;
use crate::postopt::LosCost;
use crate::search::{Algorithm, PlanOptions};
use crate::smooth::Conflict;

/// Entries per table at most: past that a memo answers what it holds and stores no more, so
/// that one change over a huge fleet cannot grow it without bound (a Dubins entry is about
/// 120 bytes with its key).
const MAX_ENTRIES: usize = 1 << 18;

/// Bytes a memo may hold at most (keys of large areas and long stretches are big): 64 MiB.
const MAX_BYTES: usize = 64 << 20;

/// Bytes of a table slot besides its key and value (control bytes, spare capacity).
const SLOT_BYTES: usize = 16;

/// A multiply-rotate hasher with a final avalanche (the keys are our own numbers, so there
/// is no flooding to defend against; SipHash would cost more than some of the work saved).
#[derive(Debug, Default, Clone, Copy)]
struct FastHasher(u64);

impl Hasher for FastHasher {
    fn write(&mut self, bytes: &[u8]) {
        let mut chunks = bytes.chunks_exact(8);
        for c in &mut chunks {
            self.write_u64(u64::from_le_bytes(c.try_into().expect("8 bytes")));
        }
        let rest = chunks.remainder();
        if !rest.is_empty() {
            let mut b = [0u8; 8];
            b[..rest.len()].copy_from_slice(rest);
            self.write_u64(u64::from_le_bytes(b) ^ ((rest.len() as u64) << 56));
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    fn write_u32(&mut self, v: u32) {
        self.write_u64(u64::from(v));
    }
    fn write_u8(&mut self, v: u8) {
        self.write_u64(u64::from(v));
    }
    fn write_usize(&mut self, v: usize) {
        self.write_u64(v as u64);
    }
    fn finish(&self) -> u64 {
        // The 64-bit finaliser of MurmurHash3: every input bit reaches the low bits, which
        // pick the bucket (coordinates such as 822.5 m have all-zero low mantissa bits).
        let mut x = self.0;
        x ^= x >> 33;
        x = x.wrapping_mul(0xff51_afd7_ed55_8ccd);
        x ^= x >> 33;
        x = x.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
        x ^ (x >> 33)
    }
}

type FastMap<K, V> = HashMap<K, V, BuildHasherDefault<FastHasher>>;

/// The cells a local search may use, exactly.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub(crate) enum RegionKey {
    /// A window `[x0, y0, x1, y1]` (inclusive).
    Window([u32; 4]),
    /// Borderland's border land (`crate::borderland`): `rings` rings of flyable cells round
    /// the `area` cells, the `stretch` cells (outside the area) and the `extra` cells; every
    /// list sorted, without repeats. The region is a function of these and the grid.
    BorderLand {
        area: Vec<u32>,
        rings: u32,
        stretch: Vec<u32>,
        extra: Vec<u32>,
    },
}

#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct SearchKey {
    start: (u32, u32),
    goal: (u32, u32),
    /// Algorithm, `k` and RA*'s weight, as bits.
    plan: (u8, u64, u64),
    region: RegionKey,
}

/// The answer of a finished search: its cells (or none when no path exists) and the nodes it
/// expanded.
#[derive(Debug, Clone)]
pub(crate) struct SearchAnswer {
    pub(crate) cells: Option<Vec<Cell>>,
    pub(crate) expanded: u64,
}

#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct PieceKey {
    points: Vec<(u64, u64)>,
    los: u8,
    clearance_bits: u64,
    post_optimize: bool,
}

/// A Dubins problem: both poses and the radius, as bits.
type DubinsKey = [u64; 7];
/// A leg check: the leg (start pose, radius, word, lengths) and the clearance, as bits.
type LegKey = ([u64; 8], u64);
/// A leg's deviation from a chord: the leg (as in [`LegKey`]) and the chord's ends, as bits.
type DeviationKey = ([u64; 8], [u64; 4]);

/// How much a memo shared (see [`RepairMemo::stats`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MemoStats {
    /// Local searches answered from the memo, and searches run (and then stored).
    pub search_hits: u64,
    pub search_runs: u64,
    /// Candidate stretches whose post-optimization came from the memo, and those computed.
    pub piece_hits: u64,
    pub piece_runs: u64,
    /// Dubins solutions taken from the memo, and solved.
    pub dubins_hits: u64,
    pub dubins_runs: u64,
    /// Exact leg checks (risk integral and clearance) taken from the memo, and run.
    pub leg_hits: u64,
    pub leg_runs: u64,
    /// Legs' largest distances from their chords taken from the memo, and measured.
    pub deviation_hits: u64,
    pub deviation_runs: u64,
}

/// Answers shared by the repairs of one map change (Borderland's searches and stretches, and
/// the smoothing after every method's repair), across UAVs and threads.
///
/// Create one per map change with the grid the repairs run on
/// ([`crate::borderland::BorderlandWorkspace::share`] hands it to a workspace) and drop it
/// afterwards. Entries are computed outside the lock; two threads asking the same question
/// at the same moment may both compute it, and get the same answer.
#[derive(Debug)]
pub struct RepairMemo {
    /// The [`RiskGrid::stamp`] of the contents it was made for.
    stamp: u64,
    searches: Mutex<FastMap<SearchKey, SearchAnswer>>,
    pieces: Mutex<FastMap<PieceKey, Option<Polyline>>>,
    dubins: Mutex<FastMap<DubinsKey, DubinsPath>>,
    legs: Mutex<FastMap<LegKey, Result<f64, Conflict>>>,
    deviations: Mutex<FastMap<DeviationKey, f64>>,
    /// The changed areas of the change the repairs run for ([`Self::diff_areas`]).
    areas: Mutex<Option<Arc<DiffAreas>>>,
    counts: [AtomicU64; 10],
    /// Bytes of the stored entries ([`Self::memory_bytes`]).
    bytes: std::sync::atomic::AtomicUsize,
}

/// Indices into [`RepairMemo::counts`].
const SEARCH_HITS: usize = 0;
const SEARCH_RUNS: usize = 1;
const PIECE_HITS: usize = 2;
const PIECE_RUNS: usize = 3;
const DUBINS_HITS: usize = 4;
const DUBINS_RUNS: usize = 5;
const LEG_HITS: usize = 6;
const LEG_RUNS: usize = 7;
const DEVIATION_HITS: usize = 8;
const DEVIATION_RUNS: usize = 9;

impl RepairMemo {
    /// An empty memo for the repairs that run on `grid`.
    pub fn new(grid: &RiskGrid) -> Self {
        Self {
            stamp: grid.stamp(),
            searches: Mutex::default(),
            pieces: Mutex::default(),
            dubins: Mutex::default(),
            legs: Mutex::default(),
            deviations: Mutex::default(),
            areas: Mutex::default(),
            counts: Default::default(),
            bytes: Default::default(),
        }
    }

    /// Whether this memo was made for `grid` as it is now (the same stamp: the same grid, or
    /// a clone, with no write since).
    pub fn is_for(&self, grid: &RiskGrid) -> bool {
        self.stamp == grid.stamp()
    }

    pub fn stats(&self) -> MemoStats {
        let c = |i: usize| self.counts[i].load(Ordering::Relaxed);
        MemoStats {
            search_hits: c(SEARCH_HITS),
            search_runs: c(SEARCH_RUNS),
            piece_hits: c(PIECE_HITS),
            piece_runs: c(PIECE_RUNS),
            dubins_hits: c(DUBINS_HITS),
            dubins_runs: c(DUBINS_RUNS),
            leg_hits: c(LEG_HITS),
            leg_runs: c(LEG_RUNS),
            deviation_hits: c(DEVIATION_HITS),
            deviation_runs: c(DEVIATION_RUNS),
        }
    }

    fn count(&self, i: usize) {
        self.counts[i].fetch_add(1, Ordering::Relaxed);
    }

    /// Bytes held by the entries (keys, answers and the tables' slots), as counted when they
    /// were stored.
    pub fn memory_bytes(&self) -> usize {
        self.bytes.load(Ordering::Relaxed)
    }

    /// Stores an entry of about `size` bytes unless its table is full ([`MAX_ENTRIES`]) or
    /// the memo holds [`MAX_BYTES`] already.
    fn insert<K: std::hash::Hash + Eq, V>(
        &self,
        m: &Mutex<FastMap<K, V>>,
        k: K,
        v: V,
        size: usize,
    ) {
        let mut t = lock(m);
        if t.len() < MAX_ENTRIES
            && self.bytes.load(Ordering::Relaxed) + size <= MAX_BYTES
            && t.insert(k, v).is_none()
        {
            self.bytes.fetch_add(size, Ordering::Relaxed);
        }
    }

    /// The stored answer of the search from `start` to `goal` with `plan` over `region`, if it
    /// fits within `max_expansions` (a search that needed more would have run out of budget).
    pub(crate) fn search(
        &self,
        start: Cell,
        goal: Cell,
        plan: &PlanOptions,
        region: &RegionKey,
        max_expansions: u64,
    ) -> Option<SearchAnswer> {
        let key = search_key(start, goal, plan, region.clone());
        let hit = lock(&self.searches)
            .get(&key)
            .filter(|a| a.expanded <= max_expansions)
            .cloned();
        if hit.is_some() {
            self.count(SEARCH_HITS);
        }
        hit
    }

    /// Stores the answer of a search that ran to its end (found a path or proved there is
    /// none); budget and cancellation errors are not answers and are never stored.
    pub(crate) fn store_search(
        &self,
        start: Cell,
        goal: Cell,
        plan: &PlanOptions,
        region: RegionKey,
        answer: SearchAnswer,
    ) {
        self.count(SEARCH_RUNS);
        let region_bytes = match &region {
            RegionKey::Window(_) => 0,
            RegionKey::BorderLand {
                area,
                stretch,
                extra,
                ..
            } => 4 * (area.len() + stretch.len() + extra.len()),
        };
        let size = std::mem::size_of::<(SearchKey, SearchAnswer)>()
            + SLOT_BYTES
            + region_bytes
            + answer
                .cells
                .as_ref()
                .map_or(0, |c| c.len() * std::mem::size_of::<Cell>());
        self.insert(
            &self.searches,
            search_key(start, goal, plan, region),
            answer,
            size,
        );
    }

    /// The post-optimized, checked candidate made from `points` with these options, or
    /// `compute()`'s answer, stored for the next repair; and whether it came from the memo.
    pub(crate) fn piece(
        &self,
        points: &[Point],
        los: LosCost,
        clearance_m: f64,
        post_optimize: bool,
        compute: impl FnOnce() -> Option<Polyline>,
    ) -> (Option<Polyline>, bool) {
        let key = PieceKey {
            points: points
                .iter()
                .map(|p| (p.x_m.to_bits(), p.y_m.to_bits()))
                .collect(),
            los: match los {
                LosCost::Exact => 0,
                LosCost::Sampled => 1,
            },
            clearance_bits: clearance_m.to_bits(),
            post_optimize,
        };
        let key_bytes = 16 * key.points.len();
        let extra =
            |v: &Option<Polyline>| key_bytes + 16 * v.as_ref().map_or(0, |p| p.points.len());
        self.get_or_store(&self.pieces, (PIECE_HITS, PIECE_RUNS), key, extra, || {
            Some(compute())
        })
        .expect("the computation always gives a value")
    }

    /// The shortest Dubins path from `qa` to `qb` with radius `radius_m`, or `solve()`'s,
    /// stored when it is one (errors are the caller's inputs and are not stored).
    pub(crate) fn dubins(
        &self,
        qa: Pose,
        qb: Pose,
        radius_m: f64,
        solve: impl FnOnce() -> Result<DubinsPath, DubinsError>,
    ) -> Result<DubinsPath, DubinsError> {
        let key: DubinsKey = [
            qa.x_m.to_bits(),
            qa.y_m.to_bits(),
            qa.heading_rad.to_bits(),
            qb.x_m.to_bits(),
            qb.y_m.to_bits(),
            qb.heading_rad.to_bits(),
            radius_m.to_bits(),
        ];
        let mut failed = None;
        let got = self.get_or_store(
            &self.dubins,
            (DUBINS_HITS, DUBINS_RUNS),
            key,
            |_| 0,
            || solve().map_err(|e| failed = Some(e)).ok(),
        );
        match (got, failed) {
            (Some((p, _)), _) => Ok(p),
            (None, Some(e)) => Err(e),
            (None, None) => unreachable!("no value without an error"),
        }
    }

    /// The exact check of `leg` with its parallels at `clearance_m` (its risk integral, or
    /// where it meets a no-fly cell or leaves the map), or `check()`'s, stored.
    pub(crate) fn leg_check(
        &self,
        leg: &DubinsPath,
        clearance_m: f64,
        check: impl FnOnce() -> Result<f64, Conflict>,
    ) -> Result<f64, Conflict> {
        let key: LegKey = (leg.bits(), clearance_m.to_bits());
        self.get_or_store(
            &self.legs,
            (LEG_HITS, LEG_RUNS),
            key,
            |_| 0,
            || Some(check()),
        )
        .expect("the check always gives a value")
        .0
    }

    /// The largest distance from `leg` to the chord `a -> b`, or `measure()`'s, stored.
    pub(crate) fn leg_deviation(
        &self,
        leg: &DubinsPath,
        a: Point,
        b: Point,
        measure: impl FnOnce() -> f64,
    ) -> f64 {
        let chord = [
            a.x_m.to_bits(),
            a.y_m.to_bits(),
            b.x_m.to_bits(),
            b.y_m.to_bits(),
        ];
        let key: DeviationKey = (leg.bits(), chord);
        let got = self.get_or_store(
            &self.deviations,
            (DEVIATION_HITS, DEVIATION_RUNS),
            key,
            |_| 0,
            || Some(measure()),
        );
        got.expect("the measure always gives a value").0
    }

    /// The 8-connected components of `diff`'s raised cells on `grid`, labelled at the first
    /// call and shared by every later one with the same change. `None` when `diff` is not
    /// known to be the change written into this memo's grid ([`DiffMap::stamps`]), or when
    /// its labels would not fit in [`MAX_BYTES`].
    pub(crate) fn diff_areas(&self, grid: &RiskGrid, diff: &DiffMap) -> Option<Arc<DiffAreas>> {
        let stamps = diff
            .stamps()
            .filter(|s| s.1 == self.stamp && self.is_for(grid))?;
        let mut slot = lock(&self.areas);
        if let Some(a) = slot.as_ref().filter(|a| a.stamps == stamps) {
            return Some(a.clone());
        }
        let size = diff.increased_count() * DiffAreas::BYTES_PER_CELL;
        if self.bytes.load(Ordering::Relaxed) + size > MAX_BYTES {
            return None;
        }
        let a = Arc::new(DiffAreas::label(grid, diff, stamps));
        self.bytes.fetch_add(a.memory_bytes(), Ordering::Relaxed);
        *slot = Some(a.clone());
        Some(a)
    }

    /// The value stored under `key` in `table`, or `compute()`'s, stored when there is one,
    /// with whether it came from the table; `hit_run` names the two counters and `extra`
    /// the bytes a value holds beyond the entry itself (heap parts, the key's included).
    fn get_or_store<K: std::hash::Hash + Eq, V: Clone>(
        &self,
        table: &Mutex<FastMap<K, V>>,
        (hit, run): (usize, usize),
        key: K,
        extra: impl Fn(&V) -> usize,
        compute: impl FnOnce() -> Option<V>,
    ) -> Option<(V, bool)> {
        if let Some(v) = lock(table).get(&key) {
            self.count(hit);
            return Some((v.clone(), true));
        }
        let v = compute()?;
        self.count(run);
        let size = std::mem::size_of::<(K, V)>() + SLOT_BYTES + extra(&v);
        self.insert(table, key, v.clone(), size);
        Some((v, false))
    }
}

/// A map change's changed areas: the 8-connected components of its raised cells
/// (`M_diff = 1`), as Borderland's flood fill finds them. Every repair of the change floods
/// the same areas (a change that crosses many paths crosses them at the same few areas), so
/// they are labelled once ([`RepairMemo::diff_areas`]) and a repair takes the components of
/// its seeds.
#[derive(Debug)]
pub(crate) struct DiffAreas {
    /// The [`DiffMap::stamps`] of the change.
    stamps: (u64, u64),
    /// Component of each raised cell (by cell index `y * width + x`).
    of_cell: FastMap<u32, u32>,
    /// Each component's cell indices, in increasing order.
    cells: Vec<Vec<u32>>,
}

impl DiffAreas {
    /// Bytes per raised cell, for the check before labelling: its table slot (with spare
    /// capacity) and its place in a component's list.
    const BYTES_PER_CELL: usize = 8 + SLOT_BYTES + 4;

    fn label(grid: &RiskGrid, diff: &DiffMap, stamps: (u64, u64)) -> Self {
        let raised = diff.increased_cells();
        let mut of_cell: FastMap<u32, u32> = FastMap::default();
        of_cell.reserve(raised.len());
        let mut cells: Vec<Vec<u32>> = Vec::new();
        let mut stack: Vec<u32> = Vec::new();
        for c in raised {
            let first = c.y * grid.width() + c.x;
            if of_cell.contains_key(&first) {
                continue;
            }
            let k = cells.len() as u32;
            of_cell.insert(first, k);
            let mut members = vec![first];
            stack.push(first);
            diff.grow_raised(grid.width(), grid.height(), &mut stack, |ni| {
                let new = !of_cell.contains_key(&ni);
                if new {
                    of_cell.insert(ni, k);
                    members.push(ni);
                }
                new
            });
            members.sort_unstable();
            cells.push(members);
        }
        Self {
            stamps,
            of_cell,
            cells,
        }
    }

    /// Bytes held: the table's slots (spare capacity included) and the components' lists.
    fn memory_bytes(&self) -> usize {
        self.of_cell.capacity() * (8 + 1)
            + self
                .cells
                .iter()
                .map(|c| std::mem::size_of::<Vec<u32>>() + 4 * c.capacity())
                .sum::<usize>()
    }

    /// The cells of the component holding raised cell `cell` (an index), if it is raised.
    pub(crate) fn component(&self, cell: u32) -> Option<&[u32]> {
        let k = *self.of_cell.get(&cell)?;
        Some(&self.cells[k as usize])
    }
}

fn search_key(start: Cell, goal: Cell, plan: &PlanOptions, region: RegionKey) -> SearchKey {
    SearchKey {
        start: (start.x, start.y),
        goal: (goal.x, goal.y),
        plan: (
            match plan.algorithm {
                Algorithm::RiskAStar => 0,
                Algorithm::AStar => 1,
                Algorithm::RaStar => 2,
            },
            plan.k.to_bits(),
            plan.ra_weight.to_bits(),
        ),
        region,
    }
}

/// Entries are whole values inserted in one step, so a lock poisoned by a panicking repair
/// still guards consistent data.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::hash::BuildHasher;

    #[test]
    fn a_stored_search_is_answered_only_within_the_budget() {
        let grid = RiskGrid::uniform(10, 10, 5.0, 0.2).unwrap();
        let memo = RepairMemo::new(&grid);
        let plan = PlanOptions::default();
        let (a, b) = (Cell::new(1, 1), Cell::new(8, 8));
        let region = RegionKey::Window([0, 0, 9, 9]);
        assert!(memo.search(a, b, &plan, &region, u64::MAX).is_none());
        memo.store_search(
            a,
            b,
            &plan,
            region.clone(),
            SearchAnswer {
                cells: Some(vec![a, b]),
                expanded: 40,
            },
        );
        // A search that needed 40 expansions would have failed with a budget of 39.
        assert!(memo.search(a, b, &plan, &region, 39).is_none());
        let hit = memo.search(a, b, &plan, &region, 40).unwrap();
        assert_eq!((hit.cells, hit.expanded), (Some(vec![a, b]), 40));
        // Any other input is another question.
        let k = PlanOptions::riskastar(1.0);
        assert!(memo.search(a, b, &k, &region, 40).is_none());
        assert!(memo.search(b, a, &plan, &region, 40).is_none());
        let other = RegionKey::Window([0, 0, 9, 8]);
        assert!(memo.search(a, b, &plan, &other, 40).is_none());
        let s = memo.stats();
        assert_eq!((s.search_hits, s.search_runs), (1, 1));
    }

    #[test]
    fn the_changed_areas_are_the_components_of_the_raised_cells() {
        use crate::delta::{MapDelta, Patch, VersionedMap};
        // Two blocks that touch at a corner (one area), a block apart from them, and a
        // lowered block (not raised: no area), on a 12 x 8 map.
        let mut map = VersionedMap::new(RiskGrid::uniform(12, 8, 5.0, 0.5).unwrap(), 1, 0);
        let patch = |x0, y0, width, height, v: f32| Patch {
            x0,
            y0,
            width,
            height,
            values: vec![v; (width * height) as usize],
        };
        let delta = MapDelta {
            epoch: 1,
            base_version: 0,
            version: 1,
            patches: vec![
                patch(1, 1, 2, 2, 0.9),
                patch(3, 3, 1, 2, 1.0),
                patch(8, 1, 2, 1, 0.7),
                patch(8, 5, 2, 2, 0.1),
            ],
        };
        let diff = map.apply(&delta).unwrap();
        let grid = &map.grid;
        let memo = RepairMemo::new(grid);
        let areas = memo
            .diff_areas(grid, &diff)
            .expect("the change written into the grid");
        let at = |x: u32, y: u32| y * 12 + x;
        let first = [at(1, 1), at(2, 1), at(1, 2), at(2, 2), at(3, 3), at(3, 4)];
        assert_eq!(areas.component(at(3, 4)), Some(&first[..]));
        assert_eq!(areas.component(at(1, 1)), Some(&first[..]));
        assert_eq!(areas.component(at(9, 1)), Some(&[at(8, 1), at(9, 1)][..]));
        assert_eq!(areas.component(at(8, 5)), None);
        assert_eq!(areas.component(at(0, 0)), None);
        // Labelled once: a second call shares them.
        let again = memo.diff_areas(grid, &diff).unwrap();
        assert!(Arc::ptr_eq(&areas, &again));
        // A change between two whole maps, or one for another grid, is not shared.
        let old = RiskGrid::uniform(12, 8, 5.0, 0.5).unwrap();
        let between = DiffMap::between(&old, grid).unwrap();
        assert!(memo.diff_areas(grid, &between).is_none());
        let other = RepairMemo::new(&old);
        assert!(other.diff_areas(&old, &diff).is_none());
    }

    #[test]
    fn the_hash_spreads_round_coordinates_over_the_buckets() {
        // Keys of points on a 5 m lattice differ only in their high bits; the buckets are
        // picked by the low bits.
        let build = BuildHasherDefault::<FastHasher>::default();
        let mut low: Vec<u64> = (0..4096u64)
            .map(|i| {
                let (x, y) = ((i % 64) as f64 * 5.0 + 2.5, (i / 64) as f64 * 5.0 + 2.5);
                build.hash_one([x.to_bits(), y.to_bits(), 10.0f64.to_bits()]) & 4095
            })
            .collect();
        low.sort_unstable();
        low.dedup();
        // A uniform hash fills about 63 % of 4096 buckets with 4096 keys.
        assert!(low.len() > 2300, "{} of 4096 buckets", low.len());
    }

    #[test]
    fn a_full_table_answers_what_it_holds_and_stores_no_more() {
        let grid = RiskGrid::uniform(4, 4, 5.0, 0.2).unwrap();
        // Full by count.
        let memo = RepairMemo::new(&grid);
        let m: Mutex<FastMap<u64, u64>> = Mutex::default();
        for k in 0..(MAX_ENTRIES as u64 + 10) {
            memo.insert(&m, k, k, 1);
        }
        {
            let t = lock(&m);
            assert_eq!(t.len(), MAX_ENTRIES);
            assert_eq!(t.get(&5), Some(&5));
            assert_eq!(t.get(&(MAX_ENTRIES as u64 + 5)), None);
        }
        assert_eq!(memo.memory_bytes(), MAX_ENTRIES);
        // Full by bytes.
        let memo = RepairMemo::new(&grid);
        let m: Mutex<FastMap<u64, u64>> = Mutex::default();
        for k in 0..100u64 {
            memo.insert(&m, k, k, MAX_BYTES / 10);
        }
        assert_eq!(lock(&m).len(), 10);
        assert_eq!(memo.memory_bytes(), 10 * (MAX_BYTES / 10));
    }

    #[test]
    fn a_memo_is_for_its_grid_until_the_grid_is_written() {
        let mut grid = RiskGrid::uniform(10, 10, 5.0, 0.2).unwrap();
        let memo = RepairMemo::new(&grid);
        assert!(memo.is_for(&grid));
        // A clone has the same contents until it is written.
        let mut twin = grid.clone();
        assert!(memo.is_for(&twin));
        twin.set(Cell::new(1, 1), 0.2).unwrap();
        assert!(!memo.is_for(&twin) && memo.is_for(&grid));
        // The same values built again are other contents as far as the memo knows.
        let again = RiskGrid::new(10, 10, 5.0, grid.r_min(), grid.values().to_vec()).unwrap();
        assert!(!memo.is_for(&again));
        grid.write_rect(0, 0, 1, 1, &[1.0]).unwrap();
        assert!(!memo.is_for(&grid));
    }
}
