//! Map updates and the differential risk-map of the paper's Sec. 4.1 (Eq. 12-14).
//!
//! A [`MapDelta`] is a list of rectangular patches of new values that takes the map from
//! `base_version` to `version` within one publisher `epoch`. Applying it to a map at any
//! other version is a [`DeltaError::VersionGap`], never a silent merge. Applying it yields the
//! [`DiffMap`] `M_diff`: 1 where the risk-cost increased, 0 elsewhere (Eq. 13).

use serde::{Deserialize, Serialize};

use crate::grid::{Cell, GridError, RiskGrid};

/// A rectangle of new risk-cost values, row-major from its top row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Patch {
    pub x0: u32,
    pub y0: u32,
    pub width: u32,
    pub height: u32,
    pub values: Vec<f32>,
}

impl Patch {
    pub fn contains(&self, c: Cell) -> bool {
        c.x >= self.x0
            && c.y >= self.y0
            && c.x < self.x0 + self.width
            && c.y < self.y0 + self.height
    }
}

/// A versioned update of the risk-map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapDelta {
    pub epoch: u64,
    pub base_version: u64,
    pub version: u64,
    pub patches: Vec<Patch>,
}

/// Why a delta could not be applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeltaError {
    #[error("version gap: map is at version {current}, delta goes from {base} to {version}")]
    VersionGap {
        current: u64,
        base: u64,
        version: u64,
    },
    #[error("delta is from epoch {got}, map is from epoch {current}")]
    EpochMismatch { current: u64, got: u64 },
    #[error("delta version {version} must be greater than its base {base}")]
    NotIncreasing { base: u64, version: u64 },
    #[error("patch {index}: {source}")]
    BadPatch {
        index: usize,
        #[source]
        source: GridError,
    },
    #[error("new map is {got_w} x {got_h}, old map is {want_w} x {want_h}")]
    SizeMismatch {
        want_w: u32,
        want_h: u32,
        got_w: u32,
        got_h: u32,
    },
}

/// One rectangle of the differential map.
#[derive(Debug, Clone, PartialEq)]
struct DiffRect {
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
    increased: Vec<bool>,
}

/// `M_diff` (Eq. 13): cells whose risk-cost went up. Stored as the changed rectangles only,
/// so a small delta on a 4096 x 4096 map costs memory in proportion to the delta.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DiffMap {
    rects: Vec<DiffRect>,
    increased: usize,
    decreased: usize,
    /// Bounding box of the cells whose risk went up (see [`DiffMap::increased_bbox`]).
    inc_box: Option<(u32, u32, u32, u32)>,
    /// The grids it lies between ([`DiffMap::stamps`]).
    stamps: Between,
}

/// The [`RiskGrid::stamp`]s before and after a change, when it was made by writing a grid.
/// Not part of the value: equal to every other one.
#[derive(Debug, Clone, Copy, Default)]
struct Between(Option<(u64, u64)>);

impl PartialEq for Between {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// The eight neighbours of a cell, as `(dx, dy)`.
pub(crate) const N8: [(i64, i64); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
];

impl DiffMap {
    /// The [`RiskGrid::stamp`] of the grid before the change and of the grid after it, when
    /// this diff is exactly what a delta wrote into it ([`VersionedMap::apply`]): no cell
    /// outside [`DiffMap::bbox`] differs between those two grid contents. `None` for a diff
    /// between two whole maps, whose grids may have other histories.
    pub fn stamps(&self) -> Option<(u64, u64)> {
        self.stamps.0
    }

    /// True when the cell's risk went up (`M_diff = 1`).
    #[inline]
    pub fn contains(&self, c: Cell) -> bool {
        // Later rectangles win: they were written later.
        for r in self.rects.iter().rev() {
            if c.x >= r.x0 && c.y >= r.y0 && c.x < r.x0 + r.w && c.y < r.y0 + r.h {
                return r.increased[((c.y - r.y0) * r.w + (c.x - r.x0)) as usize];
            }
        }
        false
    }
    /// Number of cells whose risk went up.
    pub fn increased_count(&self) -> usize {
        self.increased
    }
    /// Number of cells whose risk went down (Borderland ignores them; see the background
    /// replan in the planner service).
    pub fn decreased_count(&self) -> usize {
        self.decreased
    }
    pub fn is_empty(&self) -> bool {
        self.increased == 0
    }
    /// Grows 8-connected regions of raised cells (`M_diff = 1`) on a `width` x `height` grid:
    /// pops each cell index of `stack` (cells already claimed) and offers each of its raised
    /// neighbours to `claim`, which marks a cell new to the region and says so; a claimed
    /// cell is pushed in turn. Borderland's flood fill and the memo's labelling of whole
    /// areas ([`crate::memo`]) both grow through this one walk.
    pub(crate) fn grow_raised(
        &self,
        width: u32,
        height: u32,
        stack: &mut Vec<u32>,
        mut claim: impl FnMut(u32) -> bool,
    ) {
        let (w, h) = (i64::from(width), i64::from(height));
        while let Some(c) = stack.pop() {
            let (x, y) = (i64::from(c) % w, i64::from(c) / w);
            for (dx, dy) in N8 {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w || ny >= h {
                    continue;
                }
                let ni = (ny * w + nx) as u32;
                if self.contains(Cell::new(nx as u32, ny as u32)) && claim(ni) {
                    stack.push(ni);
                }
            }
        }
    }

    /// All cells with `M_diff = 1`.
    pub fn increased_cells(&self) -> Vec<Cell> {
        let mut v: Vec<Cell> = Vec::with_capacity(self.increased);
        for r in &self.rects {
            for (i, &b) in r.increased.iter().enumerate() {
                if b {
                    let c = Cell::new(r.x0 + i as u32 % r.w, r.y0 + i as u32 / r.w);
                    if self.contains(c) {
                        v.push(c);
                    }
                }
            }
        }
        v.sort_unstable();
        v.dedup();
        v
    }
    /// Bounding box `(x0, y0, x1, y1)` (inclusive) of the cells whose risk went up: every
    /// cell with `M_diff = 1` lies in it (`None` when there is none). Tighter than
    /// [`DiffMap::bbox`] when a rectangle was written whole but changed in a corner, or
    /// when the diff is taken between two whole maps ([`DiffMap::between`]).
    pub fn increased_bbox(&self) -> Option<(u32, u32, u32, u32)> {
        self.inc_box
    }
    /// Bounding box `(x0, y0, x1, y1)` (inclusive) of the changed rectangles.
    pub fn bbox(&self) -> Option<(u32, u32, u32, u32)> {
        let mut it = self.rects.iter();
        let f = it.next()?;
        let mut b = (f.x0, f.y0, f.x0 + f.w - 1, f.y0 + f.h - 1);
        for r in it {
            b.0 = b.0.min(r.x0);
            b.1 = b.1.min(r.y0);
            b.2 = b.2.max(r.x0 + r.w - 1);
            b.3 = b.3.max(r.y0 + r.h - 1);
        }
        Some(b)
    }

    /// `M_diff` between two whole maps of the same size (Eq. 12-14).
    pub fn between(old: &RiskGrid, new: &RiskGrid) -> Result<Self, DeltaError> {
        if old.width() != new.width() || old.height() != new.height() {
            return Err(DeltaError::SizeMismatch {
                want_w: old.width(),
                want_h: old.height(),
                got_w: new.width(),
                got_h: new.height(),
            });
        }
        let mut d = DiffMap::default();
        d.push_rect(0, 0, old.width(), old.height(), old.values(), new.values());
        Ok(d)
    }

    fn push_rect(&mut self, x0: u32, y0: u32, w: u32, h: u32, old: &[f32], new: &[f32]) {
        let mut inc = Vec::with_capacity(old.len());
        for (i, (o, n)) in old.iter().zip(new).enumerate() {
            let up = n > o;
            if up {
                self.increased += 1;
                let (x, y) = (x0 + i as u32 % w, y0 + i as u32 / w);
                self.inc_box = Some(match self.inc_box {
                    None => (x, y, x, y),
                    Some(b) => (b.0.min(x), b.1.min(y), b.2.max(x), b.3.max(y)),
                });
            } else if n < o {
                self.decreased += 1;
            }
            inc.push(up);
        }
        self.rects.push(DiffRect {
            x0,
            y0,
            w,
            h,
            increased: inc,
        });
    }
}

/// A risk-map with its version and publisher epoch.
#[derive(Debug, Clone, PartialEq)]
pub struct VersionedMap {
    pub grid: RiskGrid,
    pub epoch: u64,
    pub version: u64,
}

impl VersionedMap {
    pub fn new(grid: RiskGrid, epoch: u64, version: u64) -> Self {
        Self {
            grid,
            epoch,
            version,
        }
    }

    /// Applies a delta and returns `M_diff`. Nothing is written unless every patch is valid.
    pub fn apply(&mut self, delta: &MapDelta) -> Result<DiffMap, DeltaError> {
        if delta.epoch != self.epoch {
            return Err(DeltaError::EpochMismatch {
                current: self.epoch,
                got: delta.epoch,
            });
        }
        if delta.version <= delta.base_version {
            return Err(DeltaError::NotIncreasing {
                base: delta.base_version,
                version: delta.version,
            });
        }
        if delta.base_version != self.version {
            return Err(DeltaError::VersionGap {
                current: self.version,
                base: delta.base_version,
                version: delta.version,
            });
        }
        // Validate on a scratch copy of each rectangle first: all or nothing.
        for (i, p) in delta.patches.iter().enumerate() {
            validate_patch(&self.grid, p)
                .map_err(|source| DeltaError::BadPatch { index: i, source })?;
        }
        let mut diff = DiffMap::default();
        let before = self.grid.stamp();
        for (i, p) in delta.patches.iter().enumerate() {
            let old = self
                .grid
                .write_rect(p.x0, p.y0, p.width, p.height, &p.values)
                .map_err(|source| DeltaError::BadPatch { index: i, source })?;
            let new = self.grid.read_rect(p.x0, p.y0, p.width, p.height);
            diff.push_rect(p.x0, p.y0, p.width, p.height, &old, &new);
        }
        self.version = delta.version;
        diff.stamps = Between(Some((before, self.grid.stamp())));
        Ok(diff)
    }
}

fn validate_patch(grid: &RiskGrid, p: &Patch) -> Result<(), GridError> {
    if p.width == 0
        || p.height == 0
        || p.x0 as u64 + p.width as u64 > grid.width() as u64
        || p.y0 as u64 + p.height as u64 > grid.height() as u64
    {
        return Err(GridError::OutOfBounds {
            x: p.x0 as i64 + p.width as i64 - 1,
            y: p.y0 as i64 + p.height as i64 - 1,
            width: grid.width(),
            height: grid.height(),
        });
    }
    let n = p.width as usize * p.height as usize;
    if p.values.len() != n {
        return Err(GridError::WrongLength {
            width: p.width,
            height: p.height,
            expected: n,
            got: p.values.len(),
        });
    }
    for (i, v) in p.values.iter().enumerate() {
        if !crate::grid::is_valid_risk(*v) {
            return Err(GridError::BadValue {
                row: p.y0 + (i / p.width as usize) as u32,
                col: p.x0 + (i % p.width as usize) as u32,
                value: *v as f64,
            });
        }
    }
    Ok(())
}

/// Builds the delta that turns `old` into `new` (one patch: the bounding box of the changed
/// cells), or `None` when nothing changed.
pub fn delta_between(
    old: &RiskGrid,
    new: &RiskGrid,
    epoch: u64,
    base_version: u64,
) -> Result<Option<MapDelta>, DeltaError> {
    if old.width() != new.width() || old.height() != new.height() {
        return Err(DeltaError::SizeMismatch {
            want_w: old.width(),
            want_h: old.height(),
            got_w: new.width(),
            got_h: new.height(),
        });
    }
    let w = old.width() as usize;
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
    for (i, (a, b)) in old.values().iter().zip(new.values()).enumerate() {
        if a != b {
            let (x, y) = (i % w, i / w);
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
        }
    }
    if x0 == usize::MAX {
        return Ok(None);
    }
    let (pw, ph) = ((x1 - x0 + 1) as u32, (y1 - y0 + 1) as u32);
    Ok(Some(MapDelta {
        epoch,
        base_version,
        version: base_version + 1,
        patches: vec![Patch {
            x0: x0 as u32,
            y0: y0 as u32,
            width: pw,
            height: ph,
            values: new.read_rect(x0 as u32, y0 as u32, pw, ph),
        }],
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The box of the raised cells is that of `increased_cells`, whether the diff is taken
    /// between whole maps or from a delta's rectangles (some of them lowering risk).
    #[test]
    fn increased_bbox_bounds_exactly_the_raised_cells() {
        let mut rng = crate::rng::SplitMix64::new(8);
        for round in 0..200 {
            let g = RiskGrid::uniform(12, 9, 1.0, 0.5).unwrap();
            let mut g2 = g.clone();
            for _ in 0..rng.below(4) {
                let c = Cell::new(rng.below(12) as u32, rng.below(9) as u32);
                let v = if rng.below(2) == 0 { 0.9 } else { 0.2 };
                g2.set(c, v).unwrap();
            }
            let diff = if round % 2 == 0 {
                DiffMap::between(&g, &g2).unwrap()
            } else {
                let (x0, y0) = (rng.below(6) as u32, rng.below(4) as u32);
                let (w, h) = (1 + rng.below(6) as u32, 1 + rng.below(5) as u32);
                let mut m = VersionedMap::new(g.clone(), 1, 1);
                let d = MapDelta {
                    epoch: 1,
                    base_version: 1,
                    version: 2,
                    patches: vec![Patch {
                        x0,
                        y0,
                        width: w,
                        height: h,
                        values: g2.read_rect(x0, y0, w, h),
                    }],
                };
                m.apply(&d).unwrap()
            };
            let cells = diff.increased_cells();
            let want = cells
                .iter()
                .fold(None, |b: Option<(u32, u32, u32, u32)>, c| {
                    Some(match b {
                        None => (c.x, c.y, c.x, c.y),
                        Some(b) => (b.0.min(c.x), b.1.min(c.y), b.2.max(c.x), b.3.max(c.y)),
                    })
                });
            assert_eq!(diff.increased_bbox(), want, "{cells:?}");
        }
    }

    #[test]
    fn apply_builds_m_diff_and_rejects_gaps() {
        let g = RiskGrid::uniform(6, 6, 1.0, 0.3).unwrap();
        let mut m = VersionedMap::new(g, 7, 1);
        let d = MapDelta {
            epoch: 7,
            base_version: 1,
            version: 2,
            patches: vec![Patch {
                x0: 1,
                y0: 1,
                width: 2,
                height: 1,
                values: vec![0.9, 0.1],
            }],
        };
        let diff = m.apply(&d).unwrap();
        assert!(diff.contains(Cell::new(1, 1)));
        assert!(!diff.contains(Cell::new(2, 1)));
        assert_eq!((diff.increased_count(), diff.decreased_count()), (1, 1));
        assert_eq!(m.version, 2);
        // Same delta again: its base is no longer current.
        assert_eq!(
            m.apply(&d),
            Err(DeltaError::VersionGap {
                current: 2,
                base: 1,
                version: 2
            })
        );
        let mut wrong_epoch = d.clone();
        wrong_epoch.epoch = 8;
        assert!(matches!(
            m.apply(&wrong_epoch),
            Err(DeltaError::EpochMismatch { .. })
        ));
    }

    #[test]
    fn bad_patch_writes_nothing() {
        let g = RiskGrid::uniform(4, 4, 1.0, 0.3).unwrap();
        let mut m = VersionedMap::new(g.clone(), 0, 0);
        let d = MapDelta {
            epoch: 0,
            base_version: 0,
            version: 1,
            patches: vec![
                Patch {
                    x0: 0,
                    y0: 0,
                    width: 1,
                    height: 1,
                    values: vec![0.9],
                },
                Patch {
                    x0: 3,
                    y0: 3,
                    width: 2,
                    height: 1,
                    values: vec![0.9, 0.9],
                },
            ],
        };
        assert!(matches!(
            m.apply(&d),
            Err(DeltaError::BadPatch { index: 1, .. })
        ));
        assert_eq!(m.grid, g);
        assert_eq!(m.version, 0);
    }

    #[test]
    fn full_map_diff_and_delta_between() {
        let a = RiskGrid::uniform(5, 5, 1.0, 0.3).unwrap();
        let mut b = a.clone();
        b.set(Cell::new(4, 0), 0.8).unwrap();
        b.set(Cell::new(1, 3), 0.1).unwrap();
        let diff = DiffMap::between(&a, &b).unwrap();
        assert_eq!(diff.increased_cells(), vec![Cell::new(4, 0)]);
        let d = delta_between(&a, &b, 0, 4).unwrap().unwrap();
        assert_eq!((d.base_version, d.version), (4, 5));
        let mut m = VersionedMap::new(a, 0, 4);
        m.apply(&d).unwrap();
        assert_eq!(m.grid, b);
    }
}
