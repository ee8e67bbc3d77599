//! Landmark lower bounds for riskA* (ALT: A*, landmarks and the triangle inequality),
//! an addition to the paper: same paths and costs for `k <= 1`, fewer expansions.
//!
//! Eq. 11 bounds the cost to the goal by `r_c,min` per metre. On a city map most cells cost
//! far more than that, so riskA* expands a large share of the map before it reaches the goal.
//! A landmark `L` with exact motion costs `d_L(x)` (Eq. 8-9 over the same moves) gives
//! another lower bound, `|d_L(goal) - d_L(x)| <= d(x, goal)`: the grid graph is undirected and
//! its costs symmetric, so the triangle inequality holds both ways. The largest of these over
//! a few landmarks is a consistent heuristic (each term changes by at most the cost of a move
//! between neighbours), and so is its maximum with Eq. 11: riskA* guided by it closes every
//! cell with its optimal `g`, exactly as with Eq. 11 alone.
//!
//! Landmarks are placed by farthest-point selection: the next one is the flyable cell whose
//! motion cost to the nearest chosen landmark is largest, so they spread to the far corners
//! and along the edges of the map, where the bounds are tight for most queries.
//!
//! A set stays admissible on a later map whose risk-costs are nowhere lower (costs that only
//! rise lengthen every path and leave the bounds below the new costs);
//! [`Landmarks::admissible_on`] tells. Cells that no landmark reaches hold 0 for it: a query
//! inside such a component gets `|0 - 0| = 0` from that landmark, and a cell outside the
//! goal's component cannot reach the goal, so its bound does not matter.

use crate::grid::{Cell, NO_FLY, RiskGrid};

const SQRT2: f64 = std::f64::consts::SQRT_2;

/// Seeds tried when the first ones lie in small pockets of the map.
const SEED_TRIES: usize = 8;

/// Most landmarks a set may hold (memory: 8 bytes per cell and landmark).
pub const MAX_LANDMARKS: usize = 64;

/// Why a landmark set could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LandmarkError {
    #[error("landmark count must be 1..={MAX_LANDMARKS}, got {0}")]
    BadCount(usize),
    #[error("the map has no flyable cell to place a landmark on")]
    NoFlyableCell,
}

/// Exact motion costs (Eq. 8-9) from a few landmark cells to every cell of one map.
#[derive(Debug, Clone)]
pub struct Landmarks {
    width: u32,
    height: u32,
    cell_size_m: f64,
    cells: Vec<Cell>,
    /// `dist[i * count + l]`: cost from landmark `l` to cell `i` (0 when unreachable), one
    /// cell's landmarks side by side so that a bound reads one or two cache lines.
    dist: Vec<f64>,
    /// The risk-costs the costs were computed on, for [`Landmarks::admissible_on`].
    built_on: Vec<f32>,
}

impl Landmarks {
    /// Places `count` landmarks on `grid` (farthest-point selection, deterministic) and
    /// computes their motion costs: `count + 1` full Dijkstra searches (up to
    /// `count + 9` when the first seeds lie in small walled pockets).
    pub fn build(grid: &RiskGrid, count: usize) -> Result<Self, LandmarkError> {
        if count == 0 || count > MAX_LANDMARKS {
            return Err(LandmarkError::BadCount(count));
        }
        let n = grid.len();
        let flyable = (0..n).filter(|&i| !grid.is_no_fly_at(i)).count();
        let mut seed = (0..n)
            .find(|&i| !grid.is_no_fly_at(i))
            .ok_or(LandmarkError::NoFlyableCell)?;
        let mut field = vec![f64::INFINITY; n];
        let mut ring = Vec::new();
        // The seed only finds the first landmark: the cell farthest from it. Every landmark
        // lies in the seed's component, so a seed in a small pocket (reaching less than half
        // of the flyable cells) is replaced by the first cell it does not reach, a few times.
        let mut best: Option<(usize, usize)> = None; // (cells reached, seed)
        for _ in 0..SEED_TRIES {
            dijkstra(grid, seed, &mut field, &mut ring);
            let reached = field.iter().filter(|d| d.is_finite()).count();
            if best.is_none_or(|(r, _)| reached > r) {
                best = Some((reached, seed));
            }
            match (0..n).find(|&i| field[i].is_infinite() && !grid.is_no_fly_at(i)) {
                Some(next) if 2 * reached < flyable => seed = next,
                _ => break,
            }
        }
        if let Some((_, s)) = best
            && s != seed
        {
            seed = s;
            dijkstra(grid, seed, &mut field, &mut ring);
        }
        let mut nearest = vec![f64::INFINITY; n];
        let mut next = farthest(&field).unwrap_or(seed);
        let mut cells = Vec::with_capacity(count);
        let mut dist = vec![0.0; n * count];
        for l in 0..count {
            cells.push(grid.cell_of(next));
            dijkstra(grid, next, &mut field, &mut ring);
            for (i, &d) in field.iter().enumerate() {
                if d.is_finite() {
                    dist[i * count + l] = d;
                    nearest[i] = nearest[i].min(d);
                }
            }
            // Later landmarks stay in the first one's component (`nearest` finite there).
            match farthest(&nearest) {
                Some(i) if nearest[i] > 0.0 => next = i,
                _ => {
                    cells.truncate(l + 1);
                    break;
                }
            }
        }
        let count_built = cells.len();
        if count_built < count {
            // Fewer distinct cells than asked for (a tiny component): compact the rows.
            let mut packed = Vec::with_capacity(n * count_built);
            for row in dist.chunks_exact(count) {
                packed.extend_from_slice(&row[..count_built]);
            }
            dist = packed;
        }
        Ok(Self {
            width: grid.width(),
            height: grid.height(),
            cell_size_m: grid.cell_size_m(),
            cells,
            dist,
            built_on: grid.values().to_vec(),
        })
    }

    /// The landmark cells, in the order they were placed.
    pub fn cells(&self) -> &[Cell] {
        &self.cells
    }

    /// Number of landmarks.
    pub fn count(&self) -> usize {
        self.cells.len()
    }

    /// Bytes held (for memory reports).
    pub fn memory_bytes(&self) -> usize {
        self.dist.capacity() * 8 + self.built_on.capacity() * 4 + self.cells.capacity() * 8
    }

    /// Whether the set was built for a map of `grid`'s size and cell size.
    pub fn fits(&self, grid: &RiskGrid) -> bool {
        (self.width, self.height) == (grid.width(), grid.height())
            && self.cell_size_m == grid.cell_size_m()
    }

    /// Whether the bounds are still lower bounds on `grid`: it fits, and no cell's risk-cost
    /// is lower than on the map the set was built on (a no-fly cell stays no-fly). O(cells).
    pub fn admissible_on(&self, grid: &RiskGrid) -> bool {
        self.fits(grid)
            && grid
                .values()
                .iter()
                .zip(&self.built_on)
                .all(|(&new, &old)| new >= old || (new >= NO_FLY && old >= NO_FLY))
    }

    /// The costs from every landmark to cell index `i`.
    #[inline(always)]
    pub(crate) fn row(&self, i: usize) -> &[f64] {
        let c = self.cells.len();
        &self.dist[i * c..i * c + c]
    }

    /// The landmark lower bound on the motion cost between cells `a` and `b` (without Eq. 11).
    pub fn lower_bound(&self, grid: &RiskGrid, a: Cell, b: Cell) -> f64 {
        bound(self.row(grid.index(a)), self.row(grid.index(b)))
    }
}

/// `max_l |x_l - y_l|`, written so that it vectorizes (no NaN can occur: costs are finite).
#[inline(always)]
pub(crate) fn bound(x: &[f64], y: &[f64]) -> f64 {
    let mut m = 0.0f64;
    for (a, b) in x.iter().zip(y) {
        let d = (a - b).abs();
        m = if d > m { d } else { m };
    }
    m
}

/// The index with the largest finite value of `key` (the first on ties).
fn farthest(key: &[f64]) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, &k) in key.iter().enumerate() {
        if k.is_finite() && best.is_none_or(|(_, b)| k > b) {
            best = Some((i, k));
        }
    }
    best.map(|(i, _)| i)
}

/// Total order on the non-negative finite costs of the fallback queue.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Key(f64);
impl Eq for Key {}
impl PartialOrd for Key {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Key {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&o.0)
    }
}

/// Most buckets of [`dijkstra`]'s ring; maps whose cheapest move would need more (`r_c,min`
/// below about 3.5e-4) use a binary heap instead.
const MAX_RING: usize = 4096;

/// The flyable moves from cell `i` (no corner cutting): `(neighbour, half its length)`.
#[inline(always)]
fn moves(grid: &RiskGrid, i: usize, mut f: impl FnMut(usize, f64)) {
    let (w, h) = (grid.width() as usize, grid.height() as usize);
    let values = grid.values();
    let cs = grid.cell_size_m();
    let (half_orth, half_diag) = (0.5 * cs, 0.5 * (cs * SQRT2));
    let flyable = |i: usize| values[i] < NO_FLY;
    let (x, y) = (i % w, i / w);
    let fe = x + 1 < w && flyable(i + 1);
    let fw = x > 0 && flyable(i - 1);
    let fs = y + 1 < h && flyable(i + w);
    let fnn = y > 0 && flyable(i - w);
    for (ok, ni, half) in [
        (fe, i.wrapping_add(1), half_orth),
        (fw, i.wrapping_sub(1), half_orth),
        (fs, i.wrapping_add(w), half_orth),
        (fnn, i.wrapping_sub(w), half_orth),
        (fs && fe, i.wrapping_add(w + 1), half_diag),
        (fs && fw, (i + w).wrapping_sub(1), half_diag),
        (fnn && fe, (i + 1).wrapping_sub(w), half_diag),
        (fnn && fw, i.wrapping_sub(w + 1), half_diag),
    ] {
        if ok && flyable(ni) {
            f(ni, half);
        }
    }
}

/// Motion costs from `source` to every cell (`INFINITY` where unreachable): the search's
/// moves (8-connected, no-fly closed, no corner cutting) and Eq. 9's edge costs.
///
/// Dial's buckets of width `w` = the cheapest move (`r_c,min` times the cell size): a cell
/// taken from the lowest bucket has its final cost, since any other cell of that bucket lies
/// less than `w` below it and a move costs at least `w`. Inside a bucket the order does not
/// matter, so there is no sort; the ring needs `costliest move / w + 2` buckets.
fn dijkstra(grid: &RiskGrid, source: usize, field: &mut [f64], ring: &mut Vec<Vec<u32>>) {
    field.fill(f64::INFINITY);
    let values = grid.values();
    let cs = grid.cell_size_m();
    let width = grid.min_flyable_risk() * cs;
    let size = ((SQRT2 * cs) / width).ceil() as usize + 2;
    if size > MAX_RING {
        return dijkstra_heap(grid, source, field);
    }
    ring.iter_mut().for_each(Vec::clear);
    ring.resize_with(size.max(ring.len()), Vec::new);
    let size = ring.len() as u64;
    let bucket = |g: f64| (g / width) as u64;
    field[source] = 0.0;
    ring[0].push(source as u32);
    let (mut current, mut queued) = (0u64, 1usize);
    let mut now: Vec<u32> = Vec::new();
    while queued > 0 {
        let slot = (current % size) as usize;
        if ring[slot].is_empty() {
            current += 1;
            continue;
        }
        std::mem::swap(&mut now, &mut ring[slot]);
        queued -= now.len();
        for &i in &now {
            let i = i as usize;
            let g = field[i];
            if bucket(g) != current {
                continue; // a stale copy: the cell was reached more cheaply since
            }
            let ri = values[i] as f64;
            moves(grid, i, |ni, half| {
                let gn = g + (ri + values[ni] as f64) * half;
                if gn < field[ni] {
                    field[ni] = gn;
                    // At most one costliest move above `g`, so inside the ring; a cell that
                    // rounding leaves in the current bucket goes to its (emptied) slot and
                    // is taken in this same round, below.
                    ring[(bucket(gn) % size) as usize].push(ni as u32);
                    queued += 1;
                }
            });
        }
        now.clear();
        if ring[slot].is_empty() {
            current += 1;
        }
    }
}

/// [`dijkstra`] with a binary heap, for maps with a tiny `r_c,min`.
fn dijkstra_heap(grid: &RiskGrid, source: usize, field: &mut [f64]) {
    use std::cmp::Reverse;
    let values = grid.values();
    let mut heap = std::collections::BinaryHeap::new();
    field[source] = 0.0;
    heap.push(Reverse((Key(0.0), source as u32)));
    while let Some(Reverse((Key(g), i))) = heap.pop() {
        let i = i as usize;
        if g > field[i] {
            continue;
        }
        let ri = values[i] as f64;
        moves(grid, i, |ni, half| {
            let gn = g + (ri + values[ni] as f64) * half;
            if gn < field[ni] {
                field[ni] = gn;
                heap.push(Reverse((Key(gn), ni as u32)));
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn random_grid(rng: &mut SplitMix64, w: u32, h: u32) -> RiskGrid {
        let mut v: Vec<f32> = (0..w * h)
            .map(|_| rng.range_f64(0.05, 0.95) as f32)
            .collect();
        for _ in 0..(w * h / 60) {
            let (x, y) = (rng.below(w as u64) as u32, rng.below(h as u64) as u32);
            for yy in y..(y + 3).min(h) {
                for xx in x..(x + 3).min(w) {
                    v[(yy * w + xx) as usize] = 1.0;
                }
            }
        }
        RiskGrid::new(w, h, 5.0, 0.01, v).unwrap()
    }

    #[test]
    fn bounds_are_below_the_true_costs_and_consistent() {
        let mut rng = SplitMix64::new(5);
        for _ in 0..20 {
            let g = random_grid(&mut rng, 30, 20);
            let lm = Landmarks::build(&g, 6).unwrap();
            assert!(lm.count() >= 1);
            // True costs from one flyable cell.
            let src = (0..g.len()).find(|&i| !g.is_no_fly_at(i)).unwrap();
            let mut field = vec![0.0; g.len()];
            dijkstra(&g, src, &mut field, &mut Vec::new());
            let mut tight = 0;
            for (i, &d) in field.iter().enumerate() {
                if !d.is_finite() || g.is_no_fly_at(i) {
                    continue;
                }
                let b = lm.lower_bound(&g, g.cell_of(src), g.cell_of(i));
                assert!(b <= d * (1.0 + 1e-12) + 1e-12, "{b} > {d}");
                if b >= 0.9 * d {
                    tight += 1;
                }
            }
            assert!(tight > 0, "no bound is within 10 % of the true cost");
        }
    }

    #[test]
    fn bucket_dijkstra_equals_the_heap_dijkstra() {
        let mut rng = SplitMix64::new(9);
        for t in 0..40 {
            let (w, h) = (5 + rng.below(40) as u32, 5 + rng.below(40) as u32);
            let mut g = random_grid(&mut rng, w, h);
            if t % 3 == 0 {
                // Quantized risk: many equal costs.
                for i in 0..g.len() {
                    let c = g.cell_of(i);
                    if !g.is_no_fly(c) {
                        let q = 0.05 + 0.3 * (g.risk(c) * 3.0).floor();
                        g.set(c, q as f32).unwrap();
                    }
                }
            }
            let Some(src) = (0..g.len()).find(|&i| !g.is_no_fly_at(i)) else {
                continue;
            };
            let (mut a, mut b) = (vec![0.0; g.len()], vec![0.0; g.len()]);
            dijkstra(&g, src, &mut a, &mut Vec::new());
            b.fill(f64::INFINITY);
            dijkstra_heap(&g, src, &mut b);
            for (x, y) in a.iter().zip(&b) {
                assert!(
                    (x.is_infinite() && y.is_infinite()) || (x - y).abs() <= 1e-12 * y.max(1.0),
                    "{x} vs {y}"
                );
            }
        }
    }

    #[test]
    fn landmarks_are_spread_and_distinct() {
        let g = RiskGrid::uniform(50, 40, 5.0, 0.3).unwrap();
        let lm = Landmarks::build(&g, 4).unwrap();
        let cells = lm.cells();
        assert_eq!(cells.len(), 4);
        for (i, a) in cells.iter().enumerate() {
            for b in &cells[i + 1..] {
                assert!(a.chebyshev(*b) >= 20, "{a} and {b} are too close");
            }
        }
        // On a uniform map the first two landmarks are opposite corners.
        let corner = |c: Cell| (c.x == 0 || c.x == 49) && (c.y == 0 || c.y == 39);
        assert!(corner(cells[0]) && corner(cells[1]), "{cells:?}");
    }

    #[test]
    fn a_walled_pocket_does_not_take_the_landmarks() {
        // A 2 x 2 pocket in the top-left corner, walled off from the rest.
        let mut g = RiskGrid::uniform(40, 30, 5.0, 0.3).unwrap();
        for i in 0..3 {
            g.set(Cell::new(2, i), 1.0).unwrap();
            g.set(Cell::new(i, 2), 1.0).unwrap();
        }
        let lm = Landmarks::build(&g, 3).unwrap();
        assert_eq!(lm.count(), 3);
        for c in lm.cells() {
            assert!(c.x > 2 || c.y > 2, "landmark {c} is in the pocket");
        }
        // And they bound costs across the main area.
        assert!(lm.lower_bound(&g, Cell::new(5, 5), Cell::new(39, 29)) > 0.0);
    }

    #[test]
    fn admissibility_follows_the_risk_changes() {
        let mut g = RiskGrid::uniform(20, 20, 5.0, 0.3).unwrap();
        let lm = Landmarks::build(&g, 3).unwrap();
        assert!(lm.admissible_on(&g));
        g.set(Cell::new(5, 5), 1.0).unwrap();
        g.set(Cell::new(6, 5), 0.9).unwrap();
        assert!(lm.admissible_on(&g), "higher costs keep the bounds");
        g.set(Cell::new(7, 5), 0.1).unwrap();
        assert!(!lm.admissible_on(&g), "a lower cost breaks them");
        let other = RiskGrid::uniform(20, 21, 5.0, 0.3).unwrap();
        assert!(!lm.fits(&other) && !lm.admissible_on(&other));
    }

    #[test]
    fn bad_counts_and_maps_are_errors() {
        let g = RiskGrid::uniform(5, 5, 1.0, 0.3).unwrap();
        assert_eq!(
            Landmarks::build(&g, 0).unwrap_err(),
            LandmarkError::BadCount(0)
        );
        assert_eq!(
            Landmarks::build(&g, MAX_LANDMARKS + 1).unwrap_err(),
            LandmarkError::BadCount(MAX_LANDMARKS + 1)
        );
        let blocked = RiskGrid::uniform(5, 5, 1.0, 1.0).unwrap();
        assert_eq!(
            Landmarks::build(&blocked, 2).unwrap_err(),
            LandmarkError::NoFlyableCell
        );
        // A one-cell map holds one landmark, however many were asked for.
        let one = RiskGrid::uniform(1, 1, 1.0, 0.3).unwrap();
        assert_eq!(Landmarks::build(&one, 5).unwrap().count(), 1);
    }
}
