//! The risk grid of the paper's Sec. 2 (Eq. 1): an n x m matrix of risk-costs in (0, 1].
//!
//! Two frames are used everywhere in riskplan:
//! - **cells**: `x` = column (0 at the west edge), `y` = row counted from the *top* line of
//!   the map file (0 at the north edge), the convention of every map file format we read;
//! - **world**: metres, `x_m` east and `y_m` north, origin at the lower-left (south-west)
//!   corner of the grid. Cell `(x, y)` covers `[x*cs, (x+1)*cs] x [(h-1-y)*cs, (h-y)*cs]`.
//!
//! A cell whose risk-cost is `>= 1` is no-fly (obstacle, no-fly zone or risk above the
//! maximum acceptable one). Flyable values are floored to `r_min > 0` because the paper never
//! lets risk be zero: a zero-cost cell would make the motion cost degenerate (Sec. 3.2).

use serde::{Deserialize, Serialize};

use crate::geo::GeoRef;

/// Risk-cost value that marks a no-fly cell (`r_c >= NO_FLY`).
pub const NO_FLY: f32 = 1.0;

/// Default floor for flyable risk-costs.
pub const DEFAULT_R_MIN: f64 = 0.01;

/// `x.floor() as i64`, the same value for every `x` (saturating, NaN to 0), without the
/// library call that `f64::floor` is on baseline x86-64 (no rounding instruction before
/// SSE4.1). Line-of-sight walks and leg checks floor several coordinates per cell crossed;
/// a profile of post-optimization showed `floor` alone at a sixth of its time.
#[inline(always)]
pub fn floor_to_i64(x: f64) -> i64 {
    let t = x as i64; // truncates towards zero, saturates, NaN -> 0
    t.saturating_sub(((t as f64) > x) as i64)
}

/// `floor_to_i64(x).clamp(0, hi)` for every `x` (and `hi >= 0`), in half the instructions:
/// floor and truncation differ only below zero, where both clamp to 0. For cell indices
/// that are clamped to the map anyway (cost walks, the cell under a point of a curve).
#[inline(always)]
pub fn floor_clamped(x: f64, hi: i64) -> i64 {
    (x as i64).clamp(0, hi)
}

/// `x.ceil() as i64`, the same value for every `x`, without the library call (see
/// [`floor_to_i64`]).
#[inline(always)]
pub fn ceil_to_i64(x: f64) -> i64 {
    let t = x as i64;
    t.saturating_add(((t as f64) < x) as i64)
}

/// A grid cell: `x` = column, `y` = row from the top of the map file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Cell {
    pub x: u32,
    pub y: u32,
}

impl Cell {
    pub const fn new(x: u32, y: u32) -> Self {
        Self { x, y }
    }

    /// Chebyshev distance (number of king moves ignoring obstacles).
    pub fn chebyshev(self, other: Cell) -> u32 {
        self.x.abs_diff(other.x).max(self.y.abs_diff(other.y))
    }

    /// True when `other` is one of the 8 neighbours of `self`.
    pub fn is_adjacent(self, other: Cell) -> bool {
        self != other && self.chebyshev(other) == 1
    }
}

impl std::fmt::Display for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({}, {})", self.x, self.y)
    }
}

/// A point in the world frame, metres, x east, y north.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Point {
    pub x_m: f64,
    pub y_m: f64,
}

impl Point {
    pub const fn new(x_m: f64, y_m: f64) -> Self {
        Self { x_m, y_m }
    }
    /// The Euclidean distance, as the square root of [`Self::dist2`]: within an ulp of
    /// `hypot`, whose guard against overflow no map coordinate needs, at a tenth of its cost
    /// (it was a few per cent of a repair's instructions).
    pub fn dist(self, o: Point) -> f64 {
        self.dist2(o).sqrt()
    }
    /// The squared distance: for comparisons, without [`Self::dist`]'s square root.
    pub fn dist2(self, o: Point) -> f64 {
        let (dx, dy) = (self.x_m - o.x_m, self.y_m - o.y_m);
        dx * dx + dy * dy
    }
    pub fn lerp(self, o: Point, t: f64) -> Point {
        Point::new(
            self.x_m + (o.x_m - self.x_m) * t,
            self.y_m + (o.y_m - self.y_m) * t,
        )
    }
}

/// Errors building or addressing a grid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    #[error("grid dimensions must be positive, got {width} x {height}")]
    EmptyGrid { width: u32, height: u32 },
    #[error("grid of {width} x {height} cells is too large (at most 2^31 cells)")]
    TooLarge { width: u32, height: u32 },
    #[error("expected {expected} risk values for a {width} x {height} grid, got {got}")]
    WrongLength {
        width: u32,
        height: u32,
        expected: usize,
        got: usize,
    },
    #[error("cell size must be a finite positive number of metres, got {0}")]
    BadCellSize(f64),
    /// Finite and positive, but no map of this project's kind (1 mm cells would be a
    /// microscope, 100 km cells a continent per cell); outside the range, lengths of a
    /// 2^31-cell map overflow or vanish in `f64` and every figure of a path becomes NaN.
    #[error(
        "cell size {0:e} m is outside the supported range [{MIN_CELL_SIZE_M} m, {MAX_CELL_SIZE_M} m]"
    )]
    CellSizeOutOfRange(f64),
    #[error("r_min must be in (0, 1), got {0}")]
    BadRMin(f64),
    #[error("invalid risk-cost {value} at row {row}, column {col}: must be a number in [0, 1]")]
    BadValue { row: u32, col: u32, value: f64 },
    #[error("cell ({x}, {y}) is outside the {width} x {height} map")]
    OutOfBounds {
        x: i64,
        y: i64,
        width: u32,
        height: u32,
    },
}

/// The risk-map `M` of Eq. 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RiskGrid {
    width: u32,
    height: u32,
    cell_size_m: f64,
    r_min: f64,
    /// Row-major from the top row, `cells[y * width + x]`. Stored as f32: half the memory of
    /// f64 for 4096^2 maps, and risk data is never that precise.
    cells: Vec<f32>,
    /// Smallest flyable risk-cost actually present (the `r_c,min` of Eq. 10-11).
    min_flyable: f64,
    geo: Option<GeoRef>,
    /// The [`RiskGrid::clearance_field`], built when first asked for and dropped by every
    /// write. Not part of the value: skipped by serde and by `==`.
    #[serde(skip)]
    clearance: ClearanceCache,
    /// Which contents these are ([`RiskGrid::stamp`]). Not part of the value either.
    #[serde(skip)]
    stamp: Stamp,
}

/// A number no other grid contents had: a new one at every construction and every write,
/// kept by a clone (whose contents are the same until it is written). Equal to every other
/// one, like [`ClearanceCache`].
#[derive(Debug, Clone)]
struct Stamp(u64);

impl Stamp {
    fn fresh() -> Self {
        static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
        Self(NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed))
    }
}

impl Default for Stamp {
    fn default() -> Self {
        Self::fresh()
    }
}

impl PartialEq for Stamp {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// Cached [`RiskGrid::clearance_field`]. Equal to every other one, so that two grids with
/// the same cells compare equal whether or not one of them has built its field.
#[derive(Debug, Clone, Default)]
struct ClearanceCache(std::sync::OnceLock<Box<[u8]>>);

impl PartialEq for ClearanceCache {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// Whether `v` is a risk-cost a grid accepts: a number in `[0, 1]` (1 and only 1 is no-fly).
/// The one rule for every place that takes risk values (grids, deltas, map files).
#[inline]
pub fn is_valid_risk(v: f32) -> bool {
    (0.0..=1.0).contains(&v)
}

/// Whether `r` is an `r_min` a grid accepts: a number in `(0, 1)`.
#[inline]
pub fn is_valid_r_min(r: f64) -> bool {
    r.is_finite() && r > 0.0 && r < 1.0
}

/// Smallest cell size a grid accepts, metres (see [`GridError::CellSizeOutOfRange`]).
pub const MIN_CELL_SIZE_M: f64 = 1e-3;
/// Largest cell size a grid accepts, metres.
pub const MAX_CELL_SIZE_M: f64 = 1e5;

/// Largest value of the [`RiskGrid::clearance_field`]: cells farther than this from every
/// no-fly cell and the map's edge hold it.
pub const CLEARANCE_CAP: u8 = u8::MAX;

impl RiskGrid {
    /// Builds a grid from row-major values (top row first). Values must lie in `[0, 1]`;
    /// values `>= 1` are no-fly, flyable values are floored to `r_min`.
    pub fn new(
        width: u32,
        height: u32,
        cell_size_m: f64,
        r_min: f64,
        values: Vec<f32>,
    ) -> Result<Self, GridError> {
        if width == 0 || height == 0 {
            return Err(GridError::EmptyGrid { width, height });
        }
        if (width as u64) * (height as u64) > (1u64 << 31) {
            return Err(GridError::TooLarge { width, height });
        }
        if !(cell_size_m.is_finite() && cell_size_m > 0.0) {
            return Err(GridError::BadCellSize(cell_size_m));
        }
        if !(MIN_CELL_SIZE_M..=MAX_CELL_SIZE_M).contains(&cell_size_m) {
            return Err(GridError::CellSizeOutOfRange(cell_size_m));
        }
        if !is_valid_r_min(r_min) {
            return Err(GridError::BadRMin(r_min));
        }
        let expected = width as usize * height as usize;
        if values.len() != expected {
            return Err(GridError::WrongLength {
                width,
                height,
                expected,
                got: values.len(),
            });
        }
        let mut cells = values;
        let floor = r_min as f32;
        for (i, v) in cells.iter_mut().enumerate() {
            if !is_valid_risk(*v) {
                return Err(GridError::BadValue {
                    row: (i / width as usize) as u32,
                    col: (i % width as usize) as u32,
                    value: *v as f64,
                });
            }
            if *v < floor {
                *v = floor;
            }
        }
        let mut g = Self {
            width,
            height,
            cell_size_m,
            r_min,
            cells,
            min_flyable: 1.0,
            geo: None,
            clearance: ClearanceCache::default(),
            stamp: Stamp::fresh(),
        };
        g.recompute_min();
        Ok(g)
    }

    /// A grid of one uniform flyable risk-cost.
    pub fn uniform(
        width: u32,
        height: u32,
        cell_size_m: f64,
        risk: f64,
    ) -> Result<Self, GridError> {
        let r_min = DEFAULT_R_MIN.min(risk.max(1e-6));
        Self::new(
            width,
            height,
            cell_size_m,
            r_min,
            vec![risk as f32; width as usize * height as usize],
        )
    }

    fn recompute_min(&mut self) {
        let mut m = 1.0f32;
        for &v in &self.cells {
            if v < m {
                m = v;
            }
        }
        self.min_flyable = if m >= NO_FLY { self.r_min } else { m as f64 };
    }

    /// A number that names these contents: no other grid, and no earlier or later state of
    /// this one, has it, except a clone not written since. Work computed on a grid may be
    /// reused on any grid with the same stamp (`crate::memo`).
    pub fn stamp(&self) -> u64 {
        self.stamp.0
    }

    pub fn with_geo(mut self, geo: Option<GeoRef>) -> Self {
        self.geo = geo;
        self
    }
    pub fn geo(&self) -> Option<&GeoRef> {
        self.geo.as_ref()
    }
    pub fn set_geo(&mut self, geo: Option<GeoRef>) {
        self.geo = geo;
    }
    pub fn width(&self) -> u32 {
        self.width
    }
    pub fn height(&self) -> u32 {
        self.height
    }
    pub fn len(&self) -> usize {
        self.cells.len()
    }
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }
    pub fn cell_size_m(&self) -> f64 {
        self.cell_size_m
    }
    pub fn r_min(&self) -> f64 {
        self.r_min
    }
    /// The smallest flyable risk-cost present in the map (`r_c,min` of Eq. 11).
    pub fn min_flyable_risk(&self) -> f64 {
        self.min_flyable
    }
    /// Raw row-major values (top row first).
    pub fn values(&self) -> &[f32] {
        &self.cells
    }
    /// Width in metres.
    pub fn width_m(&self) -> f64 {
        self.width as f64 * self.cell_size_m
    }
    /// Height in metres.
    pub fn height_m(&self) -> f64 {
        self.height as f64 * self.cell_size_m
    }

    #[inline]
    pub fn index(&self, c: Cell) -> usize {
        c.y as usize * self.width as usize + c.x as usize
    }
    #[inline]
    pub fn cell_of(&self, idx: usize) -> Cell {
        Cell::new(
            (idx % self.width as usize) as u32,
            (idx / self.width as usize) as u32,
        )
    }
    #[inline]
    pub fn contains(&self, x: i64, y: i64) -> bool {
        x >= 0 && y >= 0 && x < self.width as i64 && y < self.height as i64
    }
    /// Checks that `(x, y)` is inside the map.
    pub fn check_cell(&self, x: i64, y: i64) -> Result<Cell, GridError> {
        if self.contains(x, y) {
            Ok(Cell::new(x as u32, y as u32))
        } else {
            Err(GridError::OutOfBounds {
                x,
                y,
                width: self.width,
                height: self.height,
            })
        }
    }
    /// Risk-cost of a cell (in the map, else panics: callers address cells they got from
    /// this grid).
    #[inline]
    pub fn risk(&self, c: Cell) -> f64 {
        self.cells[self.index(c)] as f64
    }
    #[inline]
    pub fn risk_at(&self, idx: usize) -> f64 {
        self.cells[idx] as f64
    }
    #[inline]
    pub fn is_no_fly(&self, c: Cell) -> bool {
        self.cells[self.index(c)] >= NO_FLY
    }
    #[inline]
    pub fn is_no_fly_at(&self, idx: usize) -> bool {
        self.cells[idx] >= NO_FLY
    }
    /// Flyable and inside the map.
    pub fn is_flyable_xy(&self, x: i64, y: i64) -> bool {
        self.contains(x, y) && !self.is_no_fly(Cell::new(x as u32, y as u32))
    }

    /// Sets one value (validated like [`RiskGrid::new`]).
    pub fn set(&mut self, c: Cell, value: f32) -> Result<(), GridError> {
        if !is_valid_risk(value) {
            return Err(GridError::BadValue {
                row: c.y,
                col: c.x,
                value: value as f64,
            });
        }
        let i = self.index(c);
        let v = value.max(self.r_min as f32);
        self.cells[i] = v;
        self.clearance = ClearanceCache::default();
        self.stamp = Stamp::fresh();
        if (v as f64) < self.min_flyable {
            self.min_flyable = v as f64;
        }
        Ok(())
    }

    /// Writes a rectangle of values (row-major, top row first) and returns the old ones.
    /// Used by map deltas; validated before anything is written.
    pub fn write_rect(
        &mut self,
        x0: u32,
        y0: u32,
        w: u32,
        h: u32,
        values: &[f32],
    ) -> Result<Vec<f32>, GridError> {
        if w == 0
            || h == 0
            || x0 as u64 + w as u64 > self.width as u64
            || y0 as u64 + h as u64 > self.height as u64
        {
            return Err(GridError::OutOfBounds {
                x: x0 as i64 + w as i64 - 1,
                y: y0 as i64 + h as i64 - 1,
                width: self.width,
                height: self.height,
            });
        }
        let n = w as usize * h as usize;
        if values.len() != n {
            return Err(GridError::WrongLength {
                width: w,
                height: h,
                expected: n,
                got: values.len(),
            });
        }
        for (i, v) in values.iter().enumerate() {
            if !is_valid_risk(*v) {
                return Err(GridError::BadValue {
                    row: y0 + (i / w as usize) as u32,
                    col: x0 + (i % w as usize) as u32,
                    value: *v as f64,
                });
            }
        }
        let mut old = Vec::with_capacity(n);
        let floor = self.r_min as f32;
        for r in 0..h {
            let base = (y0 + r) as usize * self.width as usize + x0 as usize;
            let src = &values[r as usize * w as usize..(r as usize + 1) * w as usize];
            old.extend_from_slice(&self.cells[base..base + w as usize]);
            for (d, s) in self.cells[base..base + w as usize].iter_mut().zip(src) {
                *d = s.max(floor);
            }
        }
        self.clearance = ClearanceCache::default();
        self.stamp = Stamp::fresh();
        self.recompute_min();
        Ok(old)
    }

    /// Reads a rectangle of values (row-major, top row first).
    pub fn read_rect(&self, x0: u32, y0: u32, w: u32, h: u32) -> Vec<f32> {
        let mut out = Vec::with_capacity(w as usize * h as usize);
        for r in 0..h {
            let base = (y0 + r) as usize * self.width as usize + x0 as usize;
            out.extend_from_slice(&self.cells[base..base + w as usize]);
        }
        out
    }

    /// Centre of a cell in the world frame.
    #[inline]
    pub fn cell_center(&self, c: Cell) -> Point {
        Point::new(
            (c.x as f64 + 0.5) * self.cell_size_m,
            (self.height as f64 - c.y as f64 - 0.5) * self.cell_size_m,
        )
    }

    /// Distance in metres from a world point to the closed square of a cell (0 inside it).
    pub fn dist_to_cell(&self, c: Cell, p: Point) -> f64 {
        let cs = self.cell_size_m;
        let x0 = c.x as f64 * cs;
        let y0 = (self.height as f64 - 1.0 - c.y as f64) * cs;
        let dx = (x0 - p.x_m).max(p.x_m - (x0 + cs)).max(0.0);
        let dy = (y0 - p.y_m).max(p.y_m - (y0 + cs)).max(0.0);
        dx.hypot(dy)
    }

    /// The cell containing a world point, or `None` outside the map. Points on a shared edge
    /// belong to the cell east / south of it... except on the map's own east / north edge.
    pub fn cell_at(&self, p: Point) -> Option<Cell> {
        let u = p.x_m / self.cell_size_m;
        let v = p.y_m / self.cell_size_m;
        if !(u.is_finite() && v.is_finite()) {
            return None;
        }
        if u < 0.0 || v < 0.0 || u > self.width as f64 || v > self.height as f64 {
            return None;
        }
        let cx = floor_to_i64(u).min(self.width as i64 - 1);
        let row_from_bottom = floor_to_i64(v).min(self.height as i64 - 1);
        let cy = self.height as i64 - 1 - row_from_bottom;
        Some(Cell::new(cx as u32, cy as u32))
    }

    /// True when the world point lies inside the map rectangle.
    pub fn contains_point(&self, p: Point) -> bool {
        p.x_m >= 0.0 && p.y_m >= 0.0 && p.x_m <= self.width_m() && p.y_m <= self.height_m()
    }

    /// For each cell (row-major, like [`RiskGrid::values`]), the Chebyshev distance in cells
    /// to the nearest no-fly cell or position off the map, at most [`CLEARANCE_CAP`]: 0 on a
    /// no-fly cell, 1 on a flyable cell with a no-fly cell or the map's edge among its eight
    /// neighbours, and `d` where the `(2d - 1) x (2d - 1)` block round the cell is all
    /// flyable and on the map but the next ring is not.
    ///
    /// Safety checks use it to pass a stretch of a curve or segment without walking its
    /// cells when every cell within its reach is flyable (one lookup instead of a block
    /// scan). Built on the first call (two passes over the map, one byte per cell) and kept
    /// until the grid is written; grids shared between threads build it once.
    pub fn clearance_field(&self) -> &[u8] {
        self.clearance.0.get_or_init(|| self.build_clearance())
    }

    /// The [`RiskGrid::clearance_field`] if it has been built, without building it: for
    /// checks that may use it but should not pay a pass over a large map for one query.
    pub fn clearance_field_if_built(&self) -> Option<&[u8]> {
        self.clearance.0.get().map(|b| &b[..])
    }

    /// Whether, by `field` (this grid's [`RiskGrid::clearance_field`]), every cell that a
    /// curve or segment whose points lie within `reach_m` metres of `p` along each axis can
    /// touch is flyable and on the map. `false` means "not shown": the caller walks the
    /// cells.
    ///
    /// Such points lie in cells at most `floor(reach_m / cs) + 1` columns
    /// or rows from `p`'s cell; a touch on a cell's closed boundary adds one, and rounding of
    /// the caller's geometry one more, so a field value above `floor(reach_m / cs) + 3`
    /// settles it.
    #[inline]
    pub fn clear_within(&self, field: &[u8], p: Point, reach_m: f64) -> bool {
        let r = reach_m / self.cell_size_m;
        if !(r >= 0.0 && r < (CLEARANCE_CAP - 3) as f64) {
            return false;
        }
        match self.cell_at(p) {
            Some(c) => field[self.index(c)] as u32 > r as u32 + 3,
            None => false,
        }
    }

    /// The exact two-pass chamfer transform for the chessboard metric (unit steps to all
    /// eight neighbours), with positions off the map counted as no-fly.
    fn build_clearance(&self) -> Box<[u8]> {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut d = vec![0u8; w * h];
        let at = |d: &[u8], x: isize, y: isize| -> u8 {
            if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
                0
            } else {
                d[y as usize * w + x as usize]
            }
        };
        for y in 0..h as isize {
            for x in 0..w as isize {
                let i = y as usize * w + x as usize;
                if self.cells[i] >= NO_FLY {
                    continue; // stays 0
                }
                let m = at(&d, x - 1, y)
                    .min(at(&d, x - 1, y - 1))
                    .min(at(&d, x, y - 1))
                    .min(at(&d, x + 1, y - 1));
                d[i] = m.saturating_add(1);
            }
        }
        for y in (0..h as isize).rev() {
            for x in (0..w as isize).rev() {
                let i = y as usize * w + x as usize;
                if d[i] == 0 {
                    continue;
                }
                let m = at(&d, x + 1, y)
                    .min(at(&d, x + 1, y + 1))
                    .min(at(&d, x, y + 1))
                    .min(at(&d, x - 1, y + 1));
                d[i] = d[i].min(m.saturating_add(1));
            }
        }
        d.into_boxed_slice()
    }

    /// Number of no-fly cells.
    pub fn no_fly_count(&self) -> usize {
        self.cells.iter().filter(|&&v| v >= NO_FLY).count()
    }
}

/// Tests: a `w x h` grid of `cs`-metre cells where each cell is no-fly with probability
/// `p_no_fly` and otherwise takes `flyable(rng)` (drawn after the no-fly draw, cell by cell).
#[cfg(test)]
pub(crate) fn scattered_no_fly_grid(
    rng: &mut crate::rng::SplitMix64,
    (w, h, cs): (u32, u32, f64),
    p_no_fly: f64,
    mut flyable: impl FnMut(&mut crate::rng::SplitMix64) -> f32,
) -> RiskGrid {
    let vals: Vec<f32> = (0..w * h)
        .map(|_| {
            if rng.range_f64(0.0, 1.0) < p_no_fly {
                1.0
            } else {
                flyable(rng)
            }
        })
        .collect();
    RiskGrid::new(w, h, cs, 0.01, vals).expect("a valid test grid")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The field by its definition: the nearest no-fly cell or off-map position, by brute
    /// force over every cell and the four edges.
    fn clearance_by_definition(g: &RiskGrid) -> Vec<u8> {
        let (w, h) = (g.width() as i64, g.height() as i64);
        let mut out = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let mut d = (x + 1).min(y + 1).min(w - x).min(h - y);
                for v in 0..h {
                    for u in 0..w {
                        if g.is_no_fly(Cell::new(u as u32, v as u32)) {
                            d = d.min((u - x).abs().max((v - y).abs()));
                        }
                    }
                }
                out.push(d.min(CLEARANCE_CAP as i64) as u8);
            }
        }
        out
    }

    #[test]
    fn the_clearance_field_is_the_chessboard_distance_to_no_fly_or_off_map() {
        let mut rng = crate::rng::SplitMix64::new(11);
        for round in 0..60 {
            let (w, h) = (1 + rng.below(40) as u32, 1 + rng.below(30) as u32);
            let p = [0.0, 0.01, 0.05, 0.3][round % 4];
            let mut g = scattered_no_fly_grid(&mut rng, (w, h, 5.0), p, |_| 0.4);
            assert_eq!(g.clearance_field(), &clearance_by_definition(&g)[..]);
            // A write drops the field; the next call sees the new cells.
            let c = Cell::new(rng.below(w as u64) as u32, rng.below(h as u64) as u32);
            let before = g.clone();
            let old = g.values()[g.index(c)];
            g.set(c, 1.0).unwrap();
            assert!(g.clearance_field_if_built().is_none());
            assert_eq!(g.clearance_field(), &clearance_by_definition(&g)[..]);
            assert_eq!(g.clearance_field()[g.index(c)], 0);
            g.write_rect(c.x, c.y, 1, 1, &[old]).unwrap();
            assert_eq!(g.clearance_field(), &clearance_by_definition(&g)[..]);
            // Equality ignores whether the field was built.
            assert_eq!(g, before);
        }
        // Far from everything the field saturates at the cap.
        let big = RiskGrid::uniform(600, 600, 1.0, 0.5).unwrap();
        assert_eq!(big.clearance_field()[300 * 600 + 300], CLEARANCE_CAP);
        assert_eq!(big.clearance_field()[100 * 600 + 300], 101);
    }

    #[test]
    fn floor_and_ceil_to_i64_are_floor_and_ceil_as_i64() {
        let mut rng = crate::rng::SplitMix64::new(3);
        let mut xs = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            1e-300,
            -1e-300,
            2.5,
            -2.5,
            1e15 + 0.5,
            -(1e15 + 0.5),
            9.2e18,
            -9.2e18,
            1e19,
            -1e19,
            i64::MAX as f64,
            i64::MIN as f64,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            f64::MAX,
            f64::MIN,
            f64::EPSILON,
            1.0 - f64::EPSILON,
            -1.0 + f64::EPSILON,
        ];
        for _ in 0..100_000 {
            xs.push(f64::from_bits(rng.next_u64()));
            xs.push(rng.range_f64(-5000.0, 5000.0));
            xs.push((rng.below(20_000) as f64 - 10_000.0) * 0.25);
        }
        for x in xs {
            assert_eq!(floor_to_i64(x), x.floor() as i64, "{x:e}");
            assert_eq!(ceil_to_i64(x), x.ceil() as i64, "{x:e}");
            for hi in [0, 1, 338, i64::MAX] {
                assert_eq!(
                    floor_clamped(x, hi),
                    floor_to_i64(x).clamp(0, hi),
                    "{x:e} {hi}"
                );
            }
        }
    }

    #[test]
    fn world_frame_origin_is_south_west() {
        let g = RiskGrid::uniform(4, 3, 5.0, 0.5).unwrap();
        // Top-left cell (0,0) is the north-west one.
        assert_eq!(g.cell_center(Cell::new(0, 0)), Point::new(2.5, 12.5));
        assert_eq!(g.cell_center(Cell::new(0, 2)), Point::new(2.5, 2.5));
        assert_eq!(g.cell_at(Point::new(2.5, 2.5)), Some(Cell::new(0, 2)));
        assert_eq!(g.cell_at(Point::new(19.9, 14.9)), Some(Cell::new(3, 0)));
        assert_eq!(g.cell_at(Point::new(20.0, 15.0)), Some(Cell::new(3, 0)));
        assert_eq!(g.cell_at(Point::new(-0.1, 1.0)), None);
    }

    #[test]
    fn rejects_bad_values_naming_row_and_column() {
        let mut v = vec![0.5f32; 6];
        v[4] = f32::NAN;
        let e = RiskGrid::new(3, 2, 1.0, 0.01, v).unwrap_err();
        assert_eq!(
            e.to_string(),
            "invalid risk-cost NaN at row 1, column 1: must be a number in [0, 1]"
        );
        let mut v = vec![0.5f32; 6];
        v[2] = 1.5;
        assert!(matches!(
            RiskGrid::new(3, 2, 1.0, 0.01, v),
            Err(GridError::BadValue { row: 0, col: 2, .. })
        ));
        let mut v = vec![0.5f32; 6];
        v[0] = -0.1;
        assert!(matches!(
            RiskGrid::new(3, 2, 1.0, 0.01, v),
            Err(GridError::BadValue { row: 0, col: 0, .. })
        ));
        assert!(matches!(
            RiskGrid::new(3, 2, 1.0, 0.01, vec![0.5; 5]),
            Err(GridError::WrongLength { .. })
        ));
        assert!(matches!(
            RiskGrid::new(3, 2, 0.0, 0.01, vec![0.5; 6]),
            Err(GridError::BadCellSize(_))
        ));
        for cs in [1e308, 1e5 * 1.000_001, 1e-300, 0.000_999] {
            let e = RiskGrid::new(3, 2, cs, 0.01, vec![0.5; 6]).unwrap_err();
            assert_eq!(e, GridError::CellSizeOutOfRange(cs));
        }
        assert_eq!(
            GridError::CellSizeOutOfRange(1e308).to_string(),
            "cell size 1e308 m is outside the supported range [0.001 m, 100000 m]"
        );
        for cs in [MIN_CELL_SIZE_M, MAX_CELL_SIZE_M, 0.05] {
            assert!(RiskGrid::new(3, 2, cs, 0.01, vec![0.5; 6]).is_ok(), "{cs}");
        }
        assert!(matches!(
            RiskGrid::new(3, 2, 1.0, 0.0, vec![0.5; 6]),
            Err(GridError::BadRMin(_))
        ));
    }

    #[test]
    fn floors_to_r_min_and_tracks_minimum() {
        let g = RiskGrid::new(2, 1, 1.0, 0.05, vec![0.0, 1.0]).unwrap();
        assert_eq!(g.risk(Cell::new(0, 0)), 0.05f32 as f64);
        assert!(g.is_no_fly(Cell::new(1, 0)));
        assert_eq!(g.min_flyable_risk(), 0.05f32 as f64);
    }

    #[test]
    fn rect_roundtrip() {
        let mut g = RiskGrid::uniform(5, 5, 1.0, 0.2).unwrap();
        let old = g.write_rect(1, 2, 2, 2, &[0.9, 0.8, 1.0, 0.3]).unwrap();
        assert_eq!(old, vec![0.2f32; 4]);
        assert_eq!(g.read_rect(1, 2, 2, 2), vec![0.9, 0.8, 1.0, 0.3]);
        assert!(g.write_rect(4, 4, 2, 1, &[0.1, 0.1]).is_err());
        assert!(g.write_rect(0, 0, 1, 1, &[2.0]).is_err());
    }
}
