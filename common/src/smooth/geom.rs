//! Geometry of smoothed curves over the grid: which cells a Dubins primitive touches (exactly,
//! closed cells, like `los` for straight segments), the risk integral along it, and the
//! closest point on it.
//!
//! An arc is cut at every angle where it crosses a column or row line and at its extreme
//! points (angles multiple of pi/2); between two cuts it lies inside one cell. Every cut point
//! touches all cells whose closed square (widened by `los::TOUCH_EPS` cells) contains it, so an
//! arc that grazes a cell corner or is tangent to a cell edge touches that cell, the same rule
//! straight segments follow.

use std::f64::consts::{FRAC_PI_2, TAU};

use crate::dubins::{DubinsPath, Pose, Steer, advance};
use crate::grid::{Cell, Point, RiskGrid, ceil_to_i64, floor_clamped, floor_to_i64};
use crate::los::{self, TOUCH_EPS};

/// One primitive of a Dubins path in world coordinates.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Shape {
    Line {
        a: Point,
        b: Point,
    },
    /// Circle centre `c`, radius `r`; the point at angle `a0` is the start, `sweep` is signed
    /// (positive counter-clockwise).
    Arc {
        c: Point,
        r: f64,
        a0: f64,
        sweep: f64,
    },
}

/// A primitive with its start pose and length.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Piece {
    pub start: Pose,
    pub steer: Steer,
    pub len: f64,
    pub radius: f64,
    pub shape: Shape,
}

impl Piece {
    pub fn pose_at(&self, s: f64) -> Pose {
        advance(self.start, self.steer, s.clamp(0.0, self.len), self.radius)
    }
}

/// The at most three primitives of a Dubins path, without a heap allocation (curve checks
/// ask for them for every leg they look at).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Pieces([Option<Piece>; 3]);

impl Pieces {
    pub(crate) fn iter(&self) -> impl Iterator<Item = &Piece> {
        self.0.iter().flatten()
    }
}

impl IntoIterator for Pieces {
    type Item = Piece;
    type IntoIter = std::iter::Flatten<std::array::IntoIter<Option<Piece>, 3>>;
    fn into_iter(self) -> Self::IntoIter {
        self.0.into_iter().flatten()
    }
}

/// The non-empty primitives of a path, in order.
pub(crate) fn pieces(path: &DubinsPath) -> Pieces {
    // Each of the path's three segments in its slot; an empty one stays `None`.
    let mut out = Pieces([None; 3]);
    let mut p = path.start;
    let rho = path.radius_m;
    for (slot, (steer, len)) in out.0.iter_mut().zip(path.segments()) {
        let end = advance(p, steer, len, rho);
        if len > 0.0 {
            let (s, c) = p.heading_rad.sin_cos();
            let shape = match steer {
                Steer::Straight => Shape::Line {
                    a: p.point(),
                    b: end.point(),
                },
                Steer::Left => Shape::Arc {
                    c: Point::new(p.x_m - rho * s, p.y_m + rho * c),
                    r: rho,
                    a0: p.heading_rad - FRAC_PI_2,
                    sweep: len / rho,
                },
                Steer::Right => Shape::Arc {
                    c: Point::new(p.x_m + rho * s, p.y_m - rho * c),
                    r: rho,
                    a0: p.heading_rad + FRAC_PI_2,
                    sweep: -len / rho,
                },
            };
            *slot = Some(Piece {
                start: p,
                steer,
                len,
                radius: rho,
                shape,
            });
        }
        p = end;
    }
    out
}

/// Continuous grid coordinates: `u` along columns, `w` along rows from the top.
fn to_uw(grid: &RiskGrid, p: Point) -> (f64, f64) {
    let cs = grid.cell_size_m();
    (p.x_m / cs, grid.height() as f64 - p.y_m / cs)
}

fn inside(grid: &RiskGrid, p: Point) -> bool {
    let (u, w) = to_uw(grid, p);
    u >= -TOUCH_EPS
        && w >= -TOUCH_EPS
        && u <= grid.width() as f64 + TOUCH_EPS
        && w <= grid.height() as f64 + TOUCH_EPS
}

/// Calls `f` for each cell whose closed square contains `p` (1, 2 or 4 cells).
fn cells_at(grid: &RiskGrid, p: Point, mut f: impl FnMut(Cell) -> bool) -> bool {
    let (u, w) = to_uw(grid, p);
    let (wd, hd) = (grid.width() as i64, grid.height() as i64);
    for cx in floor_to_i64(u - TOUCH_EPS)..=floor_to_i64(u + TOUCH_EPS) {
        for cy in floor_to_i64(w - TOUCH_EPS)..=floor_to_i64(w + TOUCH_EPS) {
            if (0..wd).contains(&cx) && (0..hd).contains(&cy) && !f(Cell::new(cx as u32, cy as u32))
            {
                return false;
            }
        }
    }
    true
}

/// The first no-fly cell whose closed square contains `p`; `Err(())` when `p` is off the map.
pub(crate) fn no_fly_at(grid: &RiskGrid, p: Point) -> Result<Option<Cell>, ()> {
    if !inside(grid, p) {
        return Err(());
    }
    let mut found = None;
    cells_at(grid, p, |c| {
        if grid.is_no_fly(c) {
            found = Some(c);
        }
        found.is_none()
    });
    Ok(found)
}

/// The cell whose open square contains `p` (clamped to the map).
fn cell_of(grid: &RiskGrid, p: Point) -> Cell {
    let (u, w) = to_uw(grid, p);
    let cx = floor_clamped(u, grid.width() as i64 - 1);
    let cy = floor_clamped(w, grid.height() as i64 - 1);
    Cell::new(cx as u32, cy as u32)
}

/// The cuts of an arc walk: on the stack up to [`Cuts::INLINE`] (an arc of a few cells), on
/// the heap beyond. The same operations as a `Vec` would do, in the same order.
struct Cuts<T: Copy + Default> {
    inline: [T; INLINE_CUTS],
    n: usize,
    /// Every cut, once more were pushed than fit inline (`spilled`).
    spill: Vec<T>,
    spilled: bool,
}

const INLINE_CUTS: usize = 48;

impl<T: Copy + Default> Cuts<T> {
    fn new() -> Self {
        Self {
            inline: [T::default(); INLINE_CUTS],
            n: 0,
            spill: Vec::new(),
            spilled: false,
        }
    }

    fn push(&mut self, x: T) {
        if !self.spilled && self.n < INLINE_CUTS {
            self.inline[self.n] = x;
            self.n += 1;
        } else {
            if !self.spilled {
                self.spill.extend_from_slice(&self.inline[..self.n]);
                self.spilled = true;
            }
            self.spill.push(x);
        }
    }

    fn as_slice(&self) -> &[T] {
        if !self.spilled {
            &self.inline[..self.n]
        } else {
            &self.spill
        }
    }

    fn as_mut_slice(&mut self) -> &mut [T] {
        if !self.spilled {
            &mut self.inline[..self.n]
        } else {
            &mut self.spill
        }
    }

    fn truncate(&mut self, len: usize) {
        if !self.spilled {
            self.n = self.n.min(len);
        } else {
            self.spill.truncate(len);
        }
    }

    /// `Vec::retain`.
    fn retain(&mut self, keep: impl Fn(&T) -> bool) {
        let s = self.as_mut_slice();
        let mut k = 0;
        for i in 0..s.len() {
            if keep(&s[i]) {
                s[k] = s[i];
                k += 1;
            }
        }
        self.truncate(k);
    }

    /// `Vec::dedup_by`: drops an element `same` as the last one kept.
    fn dedup_by(&mut self, same: impl Fn(&T, &T) -> bool) {
        let s = self.as_mut_slice();
        if s.is_empty() {
            return;
        }
        let mut k = 1;
        for i in 1..s.len() {
            if !same(&s[i], &s[k - 1]) {
                s[k] = s[i];
                k += 1;
            }
        }
        self.truncate(k);
    }
}

/// A cut of an arc: its angle on the circle and its point.
#[derive(Debug, Clone, Copy, Default)]
struct Cut {
    phi: f64,
    p: Point,
}

/// Pushes the angles `base + k*2pi` that lie in `[lo, hi]`.
fn push_angles(mut out: impl FnMut(f64), base: f64, lo: f64, hi: f64) {
    let k0 = ceil_to_i64((lo - base) / TAU);
    let k1 = floor_to_i64((hi - base) / TAU);
    for k in k0..=k1 {
        out(base + k as f64 * TAU);
    }
}

/// Whether some angle `base + k*2pi` lies in `[lo, hi]` (the angles [`push_angles`] pushes).
fn holds_angle(base: f64, lo: f64, hi: f64) -> bool {
    ceil_to_i64((lo - base) / TAU) <= floor_to_i64((hi - base) / TAU)
}

/// What a walk along a curve met.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Touch {
    /// A point of the curve and a cell whose closed square contains it (`len` = 0), or an
    /// open stretch of `len` metres inside one cell; the point is `at.point(grid, cell)`.
    Cell { cell: Cell, at: At, len: f64 },
    /// The curve leaves the map near `at`.
    Outside { at: Point },
}

/// Where a [`Touch::Cell`] meets the curve: a point, or for a straight piece the point of
/// the segment nearest the cell's centre, worked out only when asked for ([`At::point`]):
/// a walk passes many cells, and only a no-fly one needs a point to report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum At {
    Point(Point),
    Nearest { a: Point, b: Point },
}

impl At {
    pub(crate) fn point(self, grid: &RiskGrid, cell: Cell) -> Point {
        match self {
            At::Point(p) => p,
            At::Nearest { a, b } => closest_on_segment(a, b, grid.cell_center(cell)),
        }
    }
}

/// Walks the cells a piece touches, in order. Stops early (returning `false`) when `f` does.
pub(crate) fn walk(grid: &RiskGrid, piece: &Piece, mut f: impl FnMut(Touch) -> bool) -> bool {
    match piece.shape {
        Shape::Line { a, b } => {
            for q in [a, b] {
                if !inside(grid, q) {
                    f(Touch::Outside { at: q });
                    return false;
                }
            }
            los::for_each_touched_cell(grid, a, b, |cell| {
                f(Touch::Cell {
                    cell,
                    at: At::Nearest { a, b },
                    len: 0.0,
                })
            })
        }
        Shape::Arc { c, r, a0, sweep } => walk_arc(grid, c, r, a0, sweep, f),
    }
}

fn walk_arc(
    grid: &RiskGrid,
    c: Point,
    r: f64,
    a0: f64,
    sweep: f64,
    mut f: impl FnMut(Touch) -> bool,
) -> bool {
    let cs = grid.cell_size_m();
    let (lo, hi) = if sweep >= 0.0 {
        (a0, a0 + sweep)
    } else {
        (a0 + sweep, a0)
    };
    // Each cut carries its point, computed without a sine or cosine where its angle comes from
    // a grid line or an axis (a walk computes a few per cell crossed, and the library's
    // `sin_cos` was the largest single cost of the leg checks).
    let at = |phi: f64| {
        let (s, co) = phi.sin_cos();
        Point::new(c.x_m + r * co, c.y_m + r * s)
    };
    let mut cuts: Cuts<Cut> = Cuts::new();
    cuts.push(Cut { phi: lo, p: at(lo) });
    cuts.push(Cut { phi: hi, p: at(hi) });
    // Extreme points: the curve's nearest approach to lines it does not cross.
    for q in ceil_to_i64(lo / FRAC_PI_2)..=floor_to_i64(hi / FRAC_PI_2) {
        let p = match q.rem_euclid(4) {
            0 => Point::new(c.x_m + r, c.y_m),
            1 => Point::new(c.x_m, c.y_m + r),
            2 => Point::new(c.x_m - r, c.y_m),
            _ => Point::new(c.x_m, c.y_m - r),
        };
        cuts.push(Cut {
            phi: q as f64 * FRAC_PI_2,
            p,
        });
    }
    // Bounding box of the arc, from its ends and extreme points.
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for cut in cuts.as_slice() {
        x0 = x0.min(cut.p.x_m);
        x1 = x1.max(cut.p.x_m);
        y0 = y0.min(cut.p.y_m);
        y1 = y1.max(cut.p.y_m);
    }
    // A column line x = k cs meets the circle at angles +-acos(v), v = (x - cx) / r, where
    // the sine is +-sqrt(1 - v^2); a row line y = k cs at asin(v) and pi - asin(v), where the
    // cosine is +-sqrt(1 - v^2).
    let mut cut_at =
        |base: f64, p: Point| push_angles(|phi| cuts.push(Cut { phi, p }), base, lo, hi);
    for k in ceil_to_i64(x0 / cs)..=floor_to_i64(x1 / cs) {
        let x = k as f64 * cs;
        let v = ((x - c.x_m) / r).clamp(-1.0, 1.0);
        let (b, h) = (v.acos(), r * (1.0 - v * v).sqrt());
        cut_at(b, Point::new(x, c.y_m + h));
        cut_at(-b, Point::new(x, c.y_m - h));
    }
    for k in ceil_to_i64(y0 / cs)..=floor_to_i64(y1 / cs) {
        let y = k as f64 * cs;
        let v = ((y - c.y_m) / r).clamp(-1.0, 1.0);
        let (b, h) = (v.asin(), r * (1.0 - v * v).sqrt());
        cut_at(b, Point::new(c.x_m + h, y));
        cut_at(std::f64::consts::PI - b, Point::new(c.x_m - h, y));
    }
    cuts.retain(|cut| (lo..=hi).contains(&cut.phi));
    cuts.as_mut_slice().sort_by(|x, y| x.phi.total_cmp(&y.phi));
    cuts.dedup_by(|x, y| x.phi == y.phi);
    let cuts = cuts.as_mut_slice();
    if sweep < 0.0 {
        cuts.reverse();
    }
    for (i, cut) in cuts.iter().enumerate() {
        let p = cut.p;
        if !inside(grid, p) {
            f(Touch::Outside { at: p });
            return false;
        }
        if !cells_at(grid, p, |cell| {
            f(Touch::Cell {
                cell,
                at: At::Point(p),
                len: 0.0,
            })
        }) {
            return false;
        }
        if let Some(next) = cuts.get(i + 1) {
            let d = (next.phi - cut.phi).abs();
            if d > 0.0 {
                // The arc's middle between the two cuts: on the bisector of their radii (they
                // are at most a quarter turn apart, the extreme points being cuts).
                let (vx, vy) = (
                    p.x_m + next.p.x_m - 2.0 * c.x_m,
                    p.y_m + next.p.y_m - 2.0 * c.y_m,
                );
                let n = (vx * vx + vy * vy).sqrt();
                let m = if n > 1e-12 * r {
                    Point::new(c.x_m + vx * (r / n), c.y_m + vy * (r / n))
                } else {
                    at(0.5 * (cut.phi + next.phi))
                };
                let cell = cell_of(grid, m);
                if !f(Touch::Cell {
                    cell,
                    at: At::Point(m),
                    len: r * d,
                }) {
                    return false;
                }
            }
        }
    }
    true
}

/// Exact risk integral along a piece (metres x risk), `None` if it leaves the map.
pub(crate) fn risk_integral(grid: &RiskGrid, piece: &Piece) -> Option<f64> {
    match piece.shape {
        Shape::Line { a, b } => los::exact_cost(grid, a, b),
        Shape::Arc { .. } => {
            let mut total = 0.0;
            let ok = walk(grid, piece, |t| match t {
                Touch::Cell { cell, len, .. } => {
                    total += grid.risk(cell) * len;
                    true
                }
                Touch::Outside { .. } => false,
            });
            ok.then_some(total)
        }
    }
}

pub(crate) fn closest_on_segment(a: Point, b: Point, p: Point) -> Point {
    let (dx, dy) = (b.x_m - a.x_m, b.y_m - a.y_m);
    let l2 = dx * dx + dy * dy;
    if l2 == 0.0 {
        return a;
    }
    let t = (((p.x_m - a.x_m) * dx + (p.y_m - a.y_m) * dy) / l2).clamp(0.0, 1.0);
    a.lerp(b, t)
}

pub(crate) fn dist_to_segment(a: Point, b: Point, p: Point) -> f64 {
    closest_on_segment(a, b, p).dist(p)
}

/// The arc length in `[lo, hi]` (local to the piece) of the point closest to `p`.
pub(crate) fn closest_local(piece: &Piece, p: Point, lo: f64, hi: f64) -> f64 {
    let lo = lo.clamp(0.0, piece.len);
    let hi = hi.clamp(lo, piece.len);
    match piece.shape {
        Shape::Line { a, .. } => {
            let (s, c) = piece.start.heading_rad.sin_cos();
            let t = (p.x_m - a.x_m) * c + (p.y_m - a.y_m) * s;
            t.clamp(lo, hi)
        }
        Shape::Arc { c, r, a0, sweep } => {
            let (dx, dy) = (p.x_m - c.x_m, p.y_m - c.y_m);
            if dx == 0.0 && dy == 0.0 {
                return lo;
            }
            let phi = dy.atan2(dx);
            // Angle travelled from the start to reach the point's direction, in [0, 2pi).
            let delta = if sweep >= 0.0 {
                crate::dubins::rem_tau(phi - a0)
            } else {
                crate::dubins::rem_tau(a0 - phi)
            };
            let (d_lo, d_hi) = (lo / r, hi / r);
            if (d_lo..=d_hi).contains(&delta) {
                return delta * r;
            }
            // Outside the range: the nearer end in angle is the nearer end in distance.
            let ang = |x: f64| {
                let d = crate::dubins::rem_tau(delta - x);
                d.min(TAU - d)
            };
            if ang(d_lo) <= ang(d_hi) { lo } else { hi }
        }
    }
}

/// Largest distance from a piece to the segment `a -> b`, exactly. On a line the distance to
/// a convex set is convex, so the ends decide. On an arc the distance is smooth off the
/// segment, so its maximum is at an end of the arc or where the arc point is farthest along
/// the segment's normal or from one of its ends: at most eight candidates.
pub(crate) fn max_dist_to_segment(piece: &Piece, a: Point, b: Point) -> f64 {
    match piece.shape {
        Shape::Line { a: p, b: q } => dist_to_segment(a, b, p).max(dist_to_segment(a, b, q)),
        Shape::Arc { c, r, a0, sweep } => {
            let (lo, hi) = if sweep >= 0.0 {
                (a0, a0 + sweep)
            } else {
                (a0 + sweep, a0)
            };
            let at = |phi: f64| {
                let (s, co) = phi.sin_cos();
                Point::new(c.x_m + r * co, c.y_m + r * s)
            };
            let mut best = dist_to_segment(a, b, at(lo)).max(dist_to_segment(a, b, at(hi)));
            // The other candidates are the arc's points in three directions from the centre
            // and their opposites; a direction's point is the centre plus `r` times its unit
            // vector (no sine or cosine), and its angle says whether the arc holds it.
            let (ex, ey) = (b.x_m - a.x_m, b.y_m - a.y_m);
            for (vx, vy) in [
                (-ey, ex),
                (a.x_m - c.x_m, a.y_m - c.y_m),
                (b.x_m - c.x_m, b.y_m - c.y_m),
            ] {
                let n = (vx * vx + vy * vy).sqrt();
                let base = vy.atan2(vx);
                for (sign, phi) in [(1.0, base), (-1.0, base + std::f64::consts::PI)] {
                    if holds_angle(phi, lo, hi) {
                        let p = if n > 0.0 {
                            let k = sign * r / n;
                            Point::new(c.x_m + k * vx, c.y_m + k * vy)
                        } else {
                            at(phi)
                        };
                        best = best.max(dist_to_segment(a, b, p));
                    }
                }
            }
            best
        }
    }
}

/// What [`max_dist_to_segment_bound`] needs of a piece, computed once for all the segments
/// it is measured against.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Hull {
    /// A straight piece between two points.
    Line(Point, Point),
    /// An arc of at most half a turn: its ends and its sagitta.
    Minor(Point, Point, f64),
    /// A longer arc: its circle.
    Disk(Point, f64),
}

impl Hull {
    pub(crate) fn of(piece: &Piece) -> Hull {
        match piece.shape {
            Shape::Line { a, b } => Hull::Line(a, b),
            Shape::Arc { c, r, a0, sweep } if sweep.abs() <= std::f64::consts::PI => {
                let at = |phi: f64| {
                    let (s, co) = phi.sin_cos();
                    Point::new(c.x_m + r * co, c.y_m + r * s)
                };
                Hull::Minor(at(a0), at(a0 + sweep), r * (1.0 - (0.5 * sweep).cos()))
            }
            Shape::Arc { c, r, .. } => Hull::Disk(c, r),
        }
    }
}

/// An upper bound of [`max_dist_to_segment`] without its search over candidate angles: on
/// a line the exact value; on an arc of at most half a turn, the larger of its ends'
/// distances plus its sagitta (every point of such an arc lies within the sagitta of a point
/// of its chord, and the distance to a segment is convex along the chord); on a longer arc,
/// the centre's distance plus the radius.
pub(crate) fn max_dist_to_segment_bound(hull: &Hull, a: Point, b: Point) -> f64 {
    match *hull {
        Hull::Line(p, q) => dist_to_segment(a, b, p).max(dist_to_segment(a, b, q)),
        Hull::Minor(p, q, sag) => dist_to_segment(a, b, p).max(dist_to_segment(a, b, q)) + sag,
        Hull::Disk(c, r) => dist_to_segment(a, b, c) + r,
    }
}

/// Whether a no-fly cell or the map's edge lies in the 3 x 3 block around `c`.
pub(crate) fn near_no_fly(grid: &RiskGrid, c: Cell) -> bool {
    // Clearance 0: `c` itself is no-fly; 1: a neighbour is, or lies off the map.
    grid.clearance_field()[grid.index(c)] <= 1
}

/// Walks a piece for both safety and cost: its exact risk integral, or the first no-fly cell
/// it (or, with `clearance_m > 0`, one of its parallels of [`check_clearance`]) touches, or
/// where it leaves the map, as `Err((cell, point))`. The parallels are only walked when a
/// cell the piece touches has a no-fly cell or the map's edge among its eight neighbours:
/// otherwise every point within a cell of the piece is flyable, and the clearance is below
/// a cell. A straight that the clearance field shows clear is not walked for safety at all.
pub(crate) fn check_piece_with_clearance(
    grid: &RiskGrid,
    piece: &Piece,
    clearance_m: f64,
) -> Result<f64, (Option<Cell>, Point)> {
    check_piece(grid, piece, clearance_m, true)
}

/// [`check_piece_with_clearance`]'s answer without its cost: whether the piece and its
/// parallels at `+-clearance_m` touch no no-fly cell and stay on the map. A straight is then
/// walked once, not once more for its integral.
pub(crate) fn piece_keeps_clearance(grid: &RiskGrid, piece: &Piece, clearance_m: f64) -> bool {
    check_piece(grid, piece, clearance_m, false).is_ok()
}

/// [`check_piece_with_clearance`], its cost computed only with `want_cost` (else a
/// straight's is 0).
fn check_piece(
    grid: &RiskGrid,
    piece: &Piece,
    clearance_m: f64,
    want_cost: bool,
) -> Result<f64, (Option<Cell>, Point)> {
    let wants = clearance_m > 0.0;
    // A straight whose reach (and its parallels') is all flyable by the clearance field
    // touches no no-fly cell: only its integral is computed. That reach, ends included, lies
    // at least three cells inside the map, so the integral exists.
    if let Shape::Line { a, b } = piece.shape
        && grid.clear_within(
            grid.clearance_field(),
            a.lerp(b, 0.5),
            0.5 * piece.len + clearance_m.max(0.0),
        )
    {
        return if want_cost {
            los::exact_cost(grid, a, b).ok_or((None, a))
        } else {
            Ok(0.0)
        };
    }
    let (cost, near) = check_piece_near(grid, piece, wants, want_cost)?;
    if wants && (near || clearance_m >= 0.9 * grid.cell_size_m()) {
        check_clearance(grid, piece, clearance_m)?;
    }
    Ok(cost)
}

/// The walk of [`check_piece_with_clearance`] along the piece itself; with `look_around`,
/// also whether a touched cell is next to a no-fly cell or the map's edge. Without
/// `want_cost` a straight's cost is reported as 0 (its exact integral is a second walk).
fn check_piece_near(
    grid: &RiskGrid,
    piece: &Piece,
    look_around: bool,
    want_cost: bool,
) -> Result<(f64, bool), (Option<Cell>, Point)> {
    let mut total = 0.0;
    let mut bad: Option<(Option<Cell>, Point)> = None;
    let mut near = false;
    let mut last: Option<Cell> = None;
    let walked = walk(grid, piece, |t| match t {
        Touch::Cell { cell, at, len } => {
            if grid.is_no_fly(cell) {
                bad = Some((Some(cell), at.point(grid, cell)));
                return false;
            }
            if look_around && !near && last != Some(cell) {
                near = near_no_fly(grid, cell);
                last = Some(cell);
            }
            total += grid.risk(cell) * len;
            true
        }
        Touch::Outside { at } => {
            bad = Some((None, at));
            false
        }
    });
    if let Some(b) = bad {
        return Err(b);
    }
    match piece.shape {
        // Straight walks only list cells; their integral is the line's exact one.
        Shape::Line { a, b } if want_cost => los::exact_cost(grid, a, b)
            .ok_or((None, a))
            .map(|c| (c, near)),
        // The integral fails exactly when the walk stops without a cell to blame (an end
        // off the map by the walk's tolerance).
        Shape::Line { a, .. } if !walked => Err((None, a)),
        Shape::Line { .. } => Ok((0.0, near)),
        Shape::Arc { .. } => Ok((total, near)),
    }
}

/// The piece moved sideways by `d` metres (positive to the left of its direction): a line
/// shifted along its normal, an arc on the same centre with its radius changed. `None` when
/// an inner parallel of an arc would collapse (`d` not below the radius).
fn offset(piece: &Piece, d: f64) -> Option<Shape> {
    match piece.shape {
        Shape::Line { a, b } => {
            let (s, c) = piece.start.heading_rad.sin_cos();
            let shift = |p: Point| Point::new(p.x_m - d * s, p.y_m + d * c);
            Some(Shape::Line {
                a: shift(a),
                b: shift(b),
            })
        }
        Shape::Arc { c, r, a0, sweep } => {
            // The centre lies to the left of a counter-clockwise arc: moving left shrinks it.
            let r2 = if sweep >= 0.0 { r - d } else { r + d };
            (r2 > 1e-6).then_some(Shape::Arc {
                c,
                r: r2,
                a0,
                sweep,
            })
        }
    }
}

/// Whether a piece keeps `clearance_m` metres of room from every no-fly cell and the map's
/// edge: its two parallels at `+-clearance_m` touch neither (the piece itself is checked by
/// [`check_piece_with_clearance`]). For cells wider than the clearance that is exact, by the
/// argument of `los::segment_keeps_clearance`. `Err` names the first cell met (`None`: off
/// the map) and where. An arc tighter than the clearance fails at its centre if that is
/// no-fly.
pub(crate) fn check_clearance(
    grid: &RiskGrid,
    piece: &Piece,
    clearance_m: f64,
) -> Result<(), (Option<Cell>, Point)> {
    if clearance_m.is_nan() || clearance_m <= 0.0 {
        return Ok(());
    }
    for d in [clearance_m, -clearance_m] {
        let Some(shape) = offset(piece, d) else {
            // Only an arc tighter than the clearance: its inner parallel collapses.
            if let Shape::Arc { c, .. } = piece.shape {
                match no_fly_at(grid, c) {
                    Ok(None) => {}
                    Ok(Some(cell)) => return Err((Some(cell), c)),
                    Err(()) => return Err((None, c)),
                }
            }
            continue;
        };
        check_piece_near(grid, &Piece { shape, ..*piece }, false, false)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dubins::DubinsPath;

    /// A pose with both coordinates in `[lo, hi)` and any heading.
    fn random_pose(rng: &mut crate::rng::SplitMix64, lo: f64, hi: f64) -> Pose {
        Pose::new(
            rng.range_f64(lo, hi),
            rng.range_f64(lo, hi),
            rng.range_f64(-3.2, 3.2),
        )
    }

    /// `check_piece_with_clearance` with its straights walked, as before the clearance
    /// field's shortcut.
    fn check_piece_walked(
        grid: &RiskGrid,
        piece: &Piece,
        clearance_m: f64,
    ) -> Result<f64, (Option<Cell>, Point)> {
        let wants = clearance_m > 0.0;
        let (cost, near) = check_piece_near(grid, piece, wants, true)?;
        if wants && (near || clearance_m >= 0.9 * grid.cell_size_m()) {
            check_clearance(grid, piece, clearance_m)?;
        }
        Ok(cost)
    }

    /// The arc walk's cut buffer does what a `Vec` did: across the inline size, with repeats,
    /// signed zeros and values outside the kept range.
    #[test]
    fn the_cut_buffer_retains_sorts_and_dedups_as_a_vec() {
        let mut rng = crate::rng::SplitMix64::new(5);
        for round in 0..500 {
            let n = rng.below(130) as usize;
            let vals: Vec<f64> = (0..n)
                .map(|_| match rng.below(5) {
                    0 => 0.0,
                    1 => -0.0,
                    2 => (rng.below(6) as f64) * 0.5,
                    _ => rng.range_f64(-2.0, 4.0),
                })
                .collect();
            // Some rounds keep nothing (a range above every value), some of them spilled.
            let (lo, hi) = if round % 10 == 9 {
                (10.0, 11.0)
            } else {
                (-1.0 + round as f64 * 1e-3, 3.0)
            };
            let mut v = vals.clone();
            v.retain(|&x| (lo..=hi).contains(&x));
            v.sort_by(f64::total_cmp);
            v.dedup();
            let mut c: Cuts<f64> = Cuts::new();
            for &x in &vals {
                c.push(x);
            }
            assert_eq!(c.as_slice(), vals.as_slice());
            c.retain(|x| (lo..=hi).contains(x));
            c.as_mut_slice().sort_by(f64::total_cmp);
            c.dedup_by(|x, y| x == y);
            let bits = |s: &[f64]| s.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(c.as_slice()), bits(&v), "round {round}");
            // And it goes on taking values after that, as a Vec would.
            c.push(7.0);
            v.push(7.0);
            assert_eq!(bits(c.as_slice()), bits(&v), "round {round}");
        }
    }

    /// The cost-free check answers as the costed one, on the pieces of random Dubins legs
    /// (arcs and straights) among scattered no-fly cells and across the map's edge.
    #[test]
    fn the_cost_free_piece_check_answers_as_the_costed_one() {
        let mut rng = crate::rng::SplitMix64::new(78);
        let (mut ok, mut err) = (0, 0);
        for round in 0..2000 {
            let p = [0.0, 0.003, 0.02, 0.05][round % 4];
            let grid = crate::grid::scattered_no_fly_grid(&mut rng, (40, 40, 5.0), p, |r| {
                r.range_f64(0.05, 0.9) as f32
            });
            let (a, b) = (
                random_pose(&mut rng, -2.0, 202.0),
                random_pose(&mut rng, -2.0, 202.0),
            );
            let r = [2.5, 10.0, 40.0][rng.below(3) as usize];
            let Ok(leg) = DubinsPath::shortest(a, b, r) else {
                continue;
            };
            for piece in pieces(&leg) {
                for c in [0.0, 0.5, 1.0, 4.0, 30.0] {
                    let want = check_piece_with_clearance(&grid, &piece, c).is_ok();
                    assert_eq!(
                        piece_keeps_clearance(&grid, &piece, c),
                        want,
                        "{piece:?} c {c}"
                    );
                    if want {
                        ok += 1;
                    } else {
                        err += 1;
                    }
                }
            }
        }
        assert!(ok > 1000 && err > 1000, "{ok} clear, {err} not");
    }

    /// Straights the clearance field passes get the walk's integral; the rest the walk's
    /// answer, conflicts included.
    #[test]
    fn the_field_shortcut_for_straights_gives_the_walks_answer() {
        let mut rng = crate::rng::SplitMix64::new(77);
        let (mut by_field, mut ok, mut err) = (0, 0, 0);
        for round in 0..3000 {
            let (w, h, cs) = (40u32, 40u32, 5.0);
            let p = [0.0, 0.003, 0.02, 0.05][round % 4];
            let grid = crate::grid::scattered_no_fly_grid(&mut rng, (w, h, cs), p, |r| {
                r.range_f64(0.05, 0.9) as f32
            });
            let a = random_pose(&mut rng, -2.0, 202.0);
            let len = [1.0, 8.0, 30.0, 120.0][rng.below(4) as usize];
            let piece = Piece {
                start: a,
                steer: Steer::Straight,
                len,
                radius: 10.0,
                shape: Shape::Line {
                    a: a.point(),
                    b: advance(a, Steer::Straight, len, 10.0).point(),
                },
            };
            for c in [0.0, 0.5, 4.0, 30.0] {
                let got = check_piece_with_clearance(&grid, &piece, c);
                assert_eq!(got, check_piece_walked(&grid, &piece, c), "{piece:?} c {c}");
                assert_eq!(piece_keeps_clearance(&grid, &piece, c), got.is_ok());
                if let Shape::Line { a, b } = piece.shape
                    && grid.clear_within(grid.clearance_field(), a.lerp(b, 0.5), 0.5 * len + c)
                {
                    by_field += 1;
                }
                if got.is_ok() {
                    ok += 1;
                } else {
                    err += 1;
                }
            }
        }
        assert!(
            by_field > 150 && ok > 300 && err > 150,
            "{by_field} by the field, {ok} clear, {err} not"
        );
    }

    /// The clearance check against dense sampling: a piece it passes keeps the clearance at
    /// every sample, and a piece whose samples come clearly closer (or leave the map) fails.
    #[test]
    fn clearance_check_matches_dense_sampling() {
        let mut rng = crate::rng::SplitMix64::new(5);
        let (mut passed, mut failed) = (0, 0);
        for _ in 0..300 {
            let (w, h, cs) = (12u32, 12u32, 5.0);
            let vals: Vec<f32> = (0..w * h)
                .map(|_| {
                    if rng.range_f64(0.0, 1.0) < 0.08 {
                        1.0
                    } else {
                        0.3
                    }
                })
                .collect();
            let grid = RiskGrid::new(w, h, cs, 0.01, vals).unwrap();
            let (q0, q1) = (
                random_pose(&mut rng, 10.0, 50.0),
                random_pose(&mut rng, 10.0, 50.0),
            );
            let path = DubinsPath::shortest(q0, q1, rng.range_f64(3.0, 8.0)).unwrap();
            let c = rng.range_f64(0.2, 1.2);
            // Distance from a point to the nearest no-fly cell or the map's edge.
            let (wm, hm) = (w as f64 * cs, h as f64 * cs);
            let room = |p: Point| {
                let edge = p.x_m.min(p.y_m).min(wm - p.x_m).min(hm - p.y_m);
                (0..w)
                    .flat_map(|x| (0..h).map(move |y| Cell::new(x, y)))
                    .filter(|&cell| grid.is_no_fly(cell))
                    .map(|cell| grid.dist_to_cell(cell, p))
                    .fold(edge, f64::min)
            };
            // The check does not widen a leg's ends (they are waypoints, checked as such).
            if room(q0.point()) < c + 0.05 || room(q1.point()) < c + 0.05 {
                continue;
            }
            let ok = pieces(&path)
                .iter()
                .all(|p| check_piece_with_clearance(&grid, p, c).is_ok());
            let closest = path
                .sample_many(0.01)
                .iter()
                .map(|q| room(q.point()))
                .fold(f64::INFINITY, f64::min);
            if ok {
                passed += 1;
                assert!(closest >= c - 1e-6, "passed at {closest} m < {c} m");
            } else {
                failed += 1;
                assert!(closest <= c + 0.02, "failed at {closest} m > {c} m");
            }
        }
        assert!(
            passed > 30 && failed > 30,
            "{passed} passed, {failed} failed"
        );
    }

    #[test]
    fn exact_deviation_matches_dense_sampling() {
        let mut rng = crate::rng::SplitMix64::new(11);
        for _ in 0..400 {
            let (q0, q1) = (
                random_pose(&mut rng, 0.0, 10.0),
                random_pose(&mut rng, 0.0, 10.0),
            );
            let path = DubinsPath::shortest(q0, q1, rng.range_f64(0.3, 4.0)).unwrap();
            let (a, b) = (q0.point(), q1.point());
            let exact = pieces(&path)
                .iter()
                .map(|p| max_dist_to_segment(p, a, b))
                .fold(0.0, f64::max);
            let step = 2e-3;
            let sampled = path
                .sample_many(step)
                .iter()
                .map(|p| dist_to_segment(a, b, p.point()))
                .fold(0.0, f64::max);
            assert!(exact >= sampled - 1e-9, "exact {exact} < sampled {sampled}");
            assert!(exact <= sampled + step, "exact {exact} > sampled {sampled}");
        }
    }

    #[test]
    fn the_loose_deviation_bound_is_above_the_exact_one() {
        let mut rng = crate::rng::SplitMix64::new(23);
        let (mut minor, mut disk, mut tight) = (0, 0, 0);
        for _ in 0..2000 {
            let (q0, q1) = (
                random_pose(&mut rng, 0.0, 10.0),
                random_pose(&mut rng, 0.0, 10.0),
            );
            let path = DubinsPath::shortest(q0, q1, rng.range_f64(0.3, 4.0)).unwrap();
            // Against the leg's own chord and against unrelated segments.
            let (a, b) = if rng.below(2) == 0 {
                (q0.point(), q1.point())
            } else {
                (
                    random_pose(&mut rng, -5.0, 15.0).point(),
                    random_pose(&mut rng, -5.0, 15.0).point(),
                )
            };
            for piece in pieces(&path) {
                let hull = Hull::of(&piece);
                match hull {
                    Hull::Minor(..) => minor += 1,
                    Hull::Disk(..) => disk += 1,
                    Hull::Line(..) => {}
                }
                let exact = max_dist_to_segment(&piece, a, b);
                let loose = max_dist_to_segment_bound(&hull, a, b);
                assert!(
                    loose >= exact - 1e-12,
                    "{hull:?}: loose {loose} < exact {exact}"
                );
                if let Hull::Line(..) = hull {
                    assert_eq!(loose, exact);
                } else if loose <= exact + 1e-3 * (1.0 + exact) {
                    tight += 1;
                }
            }
        }
        assert!(
            minor > 500 && disk > 50 && tight > 50,
            "{minor} {disk} {tight}"
        );
    }
}
