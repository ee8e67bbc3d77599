//! Straight segments over the grid: which cells a segment touches (for safety) and the risk
//! integral along it (for cost).
//!
//! Safety uses the *closed* cells a segment touches, including cells it only grazes at a
//! corner or along an edge (with a tolerance of `TOUCH_EPS` cells). A diagonal grid move
//! therefore touches its two side cells, which is exactly the no-corner-cutting rule of the
//! search: post-optimized segments and grid moves obey one definition of "enters a cell".
//!
//! Cost is the exact line integral of the piecewise-constant risk (Eq. 6) along the segment.
//! On a move between two adjacent cell centres it equals the trapezoidal rule of Eq. 9
//! exactly (half the move lies in each cell), so grid paths and polylines are costed alike.
//! The paper's own version, sampling at a step comparable to the resolution, is
//! [`sampled_cost`].

use crate::grid::{Cell, Point, RiskGrid, floor_i64};

/// Tolerance, in cells, for "touches": a segment passing within this distance of a cell's
/// boundary counts as touching the cell.
pub const TOUCH_EPS: f64 = 1e-9;

/// Continuous grid coordinates: `u` = column axis, `w` = row axis from the top.
#[inline]
fn to_uw(grid: &RiskGrid, p: Point) -> (f64, f64) {
    let cs = grid.cell_size_m();
    (p.x_m / cs, grid.height() as f64 - p.y_m / cs)
}

/// Calls `f` for every cell whose closed square the segment `p -> q` touches, in order along
/// the segment. Returns `false` (early) if the segment leaves the map or `f` returns `false`.
pub fn for_each_touched_cell(
    grid: &RiskGrid,
    p: Point,
    q: Point,
    mut f: impl FnMut(Cell) -> bool,
) -> bool {
    let (u0, w0) = to_uw(grid, p);
    let (u1, w1) = to_uw(grid, q);
    let (wd, hd) = (grid.width() as f64, grid.height() as f64);
    let out = |u: f64, w: f64| {
        u < -TOUCH_EPS || w < -TOUCH_EPS || u > wd + TOUCH_EPS || w > hd + TOUCH_EPS
    };
    if !(u0.is_finite() && w0.is_finite() && u1.is_finite() && w1.is_finite())
        || out(u0, w0)
        || out(u1, w1)
    {
        return false;
    }
    let du = u1 - u0;
    let dw = w1 - w0;
    let c_first = floor_i64(u0.min(u1) - TOUCH_EPS);
    let c_last = floor_i64(u0.max(u1) + TOUCH_EPS);
    // Columns (and rows below) in the segment's direction, counted without a boxed iterator:
    // this runs for every segment a check or a walk looks at.
    let n_cols = (c_last - c_first + 1).max(0);
    for k in 0..n_cols {
        let c = if du >= 0.0 { c_first + k } else { c_last - k };
        if c < 0 || c >= grid.width() as i64 {
            // Only reachable through the tolerance at the map's own edge: nothing there.
            continue;
        }
        // Parameter interval where u lies in [c - eps, c + 1 + eps].
        let (t0, t1) = if du.abs() < 1e-15 {
            (0.0, 1.0)
        } else {
            let ta = (c as f64 - TOUCH_EPS - u0) / du;
            let tb = (c as f64 + 1.0 + TOUCH_EPS - u0) / du;
            (ta.min(tb).max(0.0), ta.max(tb).min(1.0))
        };
        if t0 > t1 {
            continue;
        }
        let wa = w0 + dw * t0;
        let wb = w0 + dw * t1;
        let r_first = floor_i64(wa.min(wb) - TOUCH_EPS);
        let r_last = floor_i64(wa.max(wb) + TOUCH_EPS);
        let n_rows = (r_last - r_first + 1).max(0);
        for k in 0..n_rows {
            let r = if dw >= 0.0 { r_first + k } else { r_last - k };
            if r < 0 || r >= grid.height() as i64 {
                continue;
            }
            if !f(Cell::new(c as u32, r as u32)) {
                return false;
            }
        }
    }
    true
}

/// True when the segment stays inside the map and touches no no-fly cell.
pub fn segment_is_clear(grid: &RiskGrid, p: Point, q: Point) -> bool {
    for_each_touched_cell(grid, p, q, |c| !grid.is_no_fly(c))
}

/// True when the segment keeps `clearance_m` metres of room from every no-fly cell (and
/// from the map's edge) on both sides: it and its two parallels at `+-clearance_m` are all
/// [`segment_is_clear`]. That is exact for cells wider than the clearance: a closed square
/// that reaches into the band between the segment and a parallel without touching either
/// would have to fit inside a strip narrower than itself. The ends are not widened (they are
/// waypoints, checked as such). `clearance_m <= 0` is [`segment_is_clear`].
pub fn segment_keeps_clearance(grid: &RiskGrid, p: Point, q: Point, clearance_m: f64) -> bool {
    if !segment_is_clear(grid, p, q) {
        return false;
    }
    let len = p.dist(q);
    if clearance_m.is_nan() || clearance_m <= 0.0 || len == 0.0 {
        return true;
    }
    let (nx, ny) = (
        -(q.y_m - p.y_m) / len * clearance_m,
        (q.x_m - p.x_m) / len * clearance_m,
    );
    [1.0, -1.0].iter().all(|&side| {
        let d = |a: Point| Point::new(a.x_m + side * nx, a.y_m + side * ny);
        segment_is_clear(grid, d(p), d(q))
    })
}

/// The cells a polyline touches, in order, without consecutive repeats.
pub fn polyline_cells(grid: &RiskGrid, points: &[Point]) -> Vec<Cell> {
    let mut out: Vec<Cell> = Vec::new();
    if points.len() == 1
        && let Some(c) = grid.cell_at(points[0])
    {
        out.push(c);
    }
    for w in points.windows(2) {
        for_each_touched_cell(grid, w[0], w[1], |c| {
            if !out.contains_last(c) {
                out.push(c);
            }
            true
        });
    }
    out
}

trait ContainsLast {
    fn contains_last(&self, c: Cell) -> bool;
}
impl ContainsLast for Vec<Cell> {
    fn contains_last(&self, c: Cell) -> bool {
        // A corner graze can revisit a cell two steps back; only drop immediate repeats and
        // those short back-steps, which carry no information for the checks.
        self.iter().rev().take(3).any(|&x| x == c)
    }
}

/// Exact integral of the risk-cost along `p -> q` (metres x risk). `None` when the segment
/// leaves the map.
pub fn exact_cost(grid: &RiskGrid, p: Point, q: Point) -> Option<f64> {
    let (u0, w0) = to_uw(grid, p);
    let (u1, w1) = to_uw(grid, q);
    let (wd, hd) = (grid.width() as f64, grid.height() as f64);
    let inside = |u: f64, w: f64| {
        u >= -TOUCH_EPS && w >= -TOUCH_EPS && u <= wd + TOUCH_EPS && w <= hd + TOUCH_EPS
    };
    if !(inside(u0, w0) && inside(u1, w1)) {
        return None;
    }
    let len = p.dist(q);
    if len == 0.0 {
        return Some(0.0);
    }
    let du = u1 - u0;
    let dw = w1 - w0;
    // Breakpoints where the segment crosses a column or row line, merged in order.
    let next_t = |a0: f64, da: f64, t: f64| -> f64 {
        if da.abs() < 1e-15 {
            return f64::INFINITY;
        }
        let a = a0 + da * t;
        let nxt = if da > 0.0 {
            a.floor() + 1.0
        } else {
            a.ceil() - 1.0
        };
        let tn = (nxt - a0) / da;
        // Guard against rounding leaving us on the same line.
        if tn <= t + 1e-15 {
            let nxt2 = if da > 0.0 { nxt + 1.0 } else { nxt - 1.0 };
            (nxt2 - a0) / da
        } else {
            tn
        }
    };
    let mut t = 0.0;
    let mut total = 0.0;
    let w = grid.width() as i64;
    let h = grid.height() as i64;
    while t < 1.0 {
        let tn = next_t(u0, du, t).min(next_t(w0, dw, t)).min(1.0);
        let tm = 0.5 * (t + tn);
        let cu = floor_i64(u0 + du * tm).clamp(0, w - 1);
        let cw = floor_i64(w0 + dw * tm).clamp(0, h - 1);
        total += grid.risk(Cell::new(cu as u32, cw as u32)) * (tn - t) * len;
        t = tn;
    }
    Some(total)
}

/// The paper's cost of a line-of-sight segment (Alg. 2, line 4): interpolate points at
/// `step_m` and sum the trapezoidal rule (Eq. 9) over them, each point taking the risk of
/// the cell it falls in. `None` when the segment leaves the map.
pub fn sampled_cost(grid: &RiskGrid, p: Point, q: Point, step_m: f64) -> Option<f64> {
    let len = p.dist(q);
    let n = ((len / step_m).ceil() as usize).max(1);
    let mut prev = grid.risk(grid.cell_at(p)?);
    let mut total = 0.0;
    for i in 1..=n {
        let pt = p.lerp(q, i as f64 / n as f64);
        let r = grid.risk(grid.cell_at(pt)?);
        total += 0.5 * (prev + r) * len / n as f64;
        prev = r;
    }
    Some(total)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touched(g: &RiskGrid, p: Point, q: Point) -> Vec<Cell> {
        let mut v = vec![];
        for_each_touched_cell(g, p, q, |c| {
            v.push(c);
            true
        });
        v
    }

    #[test]
    fn diagonal_move_touches_its_side_cells() {
        let g = RiskGrid::uniform(3, 3, 1.0, 0.5).unwrap();
        let a = g.cell_center(Cell::new(0, 2));
        let b = g.cell_center(Cell::new(1, 1));
        let mut t = touched(&g, a, b);
        t.sort();
        assert_eq!(
            t,
            vec![
                Cell::new(0, 1),
                Cell::new(0, 2),
                Cell::new(1, 1),
                Cell::new(1, 2)
            ]
        );
    }

    #[test]
    fn straight_move_touches_only_its_row() {
        let g = RiskGrid::uniform(5, 3, 2.0, 0.5).unwrap();
        let a = g.cell_center(Cell::new(0, 1));
        let b = g.cell_center(Cell::new(4, 1));
        assert_eq!(
            touched(&g, a, b),
            (0..5).map(|x| Cell::new(x, 1)).collect::<Vec<_>>()
        );
    }

    #[test]
    fn exact_cost_equals_trapezoid_on_grid_moves() {
        let mut g = RiskGrid::uniform(3, 3, 5.0, 0.2).unwrap();
        g.set(Cell::new(1, 1), 0.8).unwrap();
        let a = g.cell_center(Cell::new(0, 0));
        let b = g.cell_center(Cell::new(1, 1));
        let want = 0.5 * (0.2f32 as f64 + 0.8f32 as f64) * 5.0 * 2f64.sqrt();
        assert!((exact_cost(&g, a, b).unwrap() - want).abs() < 1e-9);
        let c = g.cell_center(Cell::new(2, 1));
        let want = 0.5 * (0.8f32 as f64 + 0.2f32 as f64) * 5.0;
        assert!((exact_cost(&g, b, c).unwrap() - want).abs() < 1e-9);
    }

    #[test]
    fn leaving_the_map_is_not_clear() {
        let g = RiskGrid::uniform(3, 3, 1.0, 0.5).unwrap();
        assert!(!segment_is_clear(
            &g,
            Point::new(0.5, 0.5),
            Point::new(3.5, 0.5)
        ));
        assert!(exact_cost(&g, Point::new(0.5, 0.5), Point::new(-1.0, 0.5)).is_none());
    }

    #[test]
    fn sampled_cost_matches_on_uniform() {
        let g = RiskGrid::uniform(10, 10, 1.0, 0.5).unwrap();
        let (p, q) = (Point::new(0.5, 0.5), Point::new(7.3, 5.1));
        let e = exact_cost(&g, p, q).unwrap();
        let s = sampled_cost(&g, p, q, 1.0).unwrap();
        assert!((e - s).abs() < 1e-9 && (e - 0.5 * p.dist(q)).abs() < 1e-9);
    }
}
