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

use crate::grid::{Cell, Point, RiskGrid, floor_clamped, floor_to_i64};

/// Tolerance, in cells, for "touches": a segment passing within this distance of a cell's
/// boundary counts as touching the cell.
pub const TOUCH_EPS: f64 = 1e-9;

/// Continuous grid coordinates: `u` = column axis, `w` = row axis from the top.
#[inline]
fn to_uw(grid: &RiskGrid, p: Point) -> (f64, f64) {
    let cs = grid.cell_size_m();
    (p.x_m / cs, grid.height() as f64 - p.y_m / cs)
}

/// Both ends of `p -> q` in continuous grid coordinates, `None` unless both lie on the map
/// (within `TOUCH_EPS` cells of it; NaN and infinite coordinates are off it).
#[inline]
fn ends_on_map(grid: &RiskGrid, p: Point, q: Point) -> Option<((f64, f64), (f64, f64))> {
    let (wd, hd) = (grid.width() as f64, grid.height() as f64);
    let inside = |(u, w): (f64, f64)| {
        u >= -TOUCH_EPS && w >= -TOUCH_EPS && u <= wd + TOUCH_EPS && w <= hd + TOUCH_EPS
    };
    let (a, b) = (to_uw(grid, p), to_uw(grid, q));
    (inside(a) && inside(b)).then_some((a, b))
}

/// The indices `floor(lo)..=floor(hi)` that lie in `0..n`, as `(first, last)`, or `None` when
/// none does. Truncation stands in for `floor`: the two differ only below zero, which is
/// below the range anyway (the lower end is raised to 0, an upper end below zero leaves
/// nothing). For every input, NaN included, this gives the indices that the loop over
/// `floor_to_i64(lo)..=floor_to_i64(hi)` skipping those outside `0..n` visits.
#[inline(always)]
fn on_map_range(lo: f64, hi: f64, n: i64) -> Option<(i64, i64)> {
    if hi < 0.0 {
        return None;
    }
    let first = (lo as i64).max(0);
    let last = (hi as i64).min(n - 1);
    (first <= last).then_some((first, last))
}

/// Calls `f` for every cell whose closed square the segment `p -> q` touches, in order along
/// the segment. Returns `false` (early) if the segment leaves the map or `f` returns `false`.
pub fn for_each_touched_cell(
    grid: &RiskGrid,
    p: Point,
    q: Point,
    mut f: impl FnMut(Cell) -> bool,
) -> bool {
    let Some(((u0, w0), (u1, w1))) = ends_on_map(grid, p, q) else {
        return false;
    };
    let du = u1 - u0;
    let dw = w1 - w0;
    // Columns in the direction of travel, then rows likewise: plain index loops (this runs
    // for every line-of-sight probe of post-optimization and every leg check, so no boxed
    // iterators and no allocation). Each range is `floor(lo)..=floor(hi)` cut to the map by
    // `on_map_range` (truncation, no floors).
    let Some((c_lo, c_hi)) = on_map_range(
        u0.min(u1) - TOUCH_EPS,
        u0.max(u1) + TOUCH_EPS,
        grid.width() as i64,
    ) else {
        return true;
    };
    for kc in 0..=(c_hi - c_lo) {
        let c = if du >= 0.0 { c_lo + kc } else { c_hi - kc };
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
        let Some((r_lo, r_hi)) = on_map_range(
            wa.min(wb) - TOUCH_EPS,
            wa.max(wb) + TOUCH_EPS,
            grid.height() as i64,
        ) else {
            continue;
        };
        for kr in 0..=(r_hi - r_lo) {
            let r = if dw >= 0.0 { r_lo + kr } else { r_hi - kr };
            if !f(Cell::new(c as u32, r as u32)) {
                return false;
            }
        }
    }
    true
}

/// True when the segment stays inside the map and touches no no-fly cell.
///
/// When the grid's clearance field has been built (the smoother and the planner service
/// build it), a segment longer than two cells whose every cell within reach is flyable is
/// passed without walking it; the field is not built here, so a single query on a large map
/// does not pay for it.
pub fn segment_is_clear(grid: &RiskGrid, p: Point, q: Point) -> bool {
    let half = half_extent(p, q);
    // Segments within two cells are walked at once: their walk costs about the lookup.
    if half >= grid.cell_size_m()
        && let Some(field) = grid.clearance_field_if_built()
        && grid.clear_within(field, p.lerp(q, 0.5), half)
    {
        return true;
    }
    walk_is_clear(grid, p, q)
}

/// [`segment_is_clear`] by walking the segment's cells.
#[inline]
fn walk_is_clear(grid: &RiskGrid, p: Point, q: Point) -> bool {
    for_each_touched_cell(grid, p, q, |c| !grid.is_no_fly(c))
}

/// How far, along either axis, a point of the segment `p -> q` lies from its middle at most.
#[inline]
fn half_extent(p: Point, q: Point) -> f64 {
    0.5 * (q.x_m - p.x_m).abs().max((q.y_m - p.y_m).abs())
}

/// True when the segment keeps `clearance_m` metres of room from every no-fly cell (and
/// from the map's edge) on both sides: it and its two parallels at `+-clearance_m` are all
/// [`segment_is_clear`]. That is exact for cells wider than the clearance: a closed square
/// that reaches into the band between the segment and a parallel without touching either
/// would have to fit inside a strip narrower than itself. The ends are not widened (they are
/// waypoints, checked as such). `clearance_m <= 0` is [`segment_is_clear`].
pub fn segment_keeps_clearance(grid: &RiskGrid, p: Point, q: Point, clearance_m: f64) -> bool {
    let half = half_extent(p, q);
    if clearance_m > 0.0
        && half >= grid.cell_size_m()
        && let Some(field) = grid.clearance_field_if_built()
        && grid.clear_within(field, p.lerp(q, 0.5), half + clearance_m)
    {
        return true;
    }
    if !walk_is_clear(grid, p, q) {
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
        walk_is_clear(grid, d(p), d(q))
    })
}

/// Whether a cell that the segment `p -> q` touches may lie in the cell box `(x0, y0, x1, y1)`
/// (inclusive). The segment lies in the box of its ends, and a touched cell is at most one
/// cell beyond their cells (a touch within `TOUCH_EPS` of a cell's side); two cells are
/// allowed. Ends off the map: `true` (let the walk decide). Lets a check for changed cells
/// skip the segments of a path far from a map change.
pub fn may_touch_box(grid: &RiskGrid, p: Point, q: Point, bb: (u32, u32, u32, u32)) -> bool {
    let (Some(a), Some(b)) = (grid.cell_at(p), grid.cell_at(q)) else {
        return true;
    };
    let (x0, x1) = (
        a.x.min(b.x).saturating_sub(2),
        a.x.max(b.x).saturating_add(2),
    );
    let (y0, y1) = (
        a.y.min(b.y).saturating_sub(2),
        a.y.max(b.y).saturating_add(2),
    );
    x0 <= bb.2 && bb.0 <= x1 && y0 <= bb.3 && bb.1 <= y1
}

/// The cells a polyline touches, in order, without consecutive repeats.
pub fn polyline_cells(grid: &RiskGrid, points: &[Point]) -> Vec<Cell> {
    // About the cells a walk meets (one per column and row line crossed), so that a long
    // path's vector is not regrown a dozen times.
    let cs = grid.cell_size_m();
    let estimate: f64 = points
        .windows(2)
        .map(|w| {
            let lines = ((w[1].x_m - w[0].x_m).abs() + (w[1].y_m - w[0].y_m).abs()) / cs;
            // A walk stays on the map: no more lines than the map has.
            lines.min((grid.width() + grid.height()) as f64) + 2.0
        })
        .sum();
    let mut out: Vec<Cell> = Vec::with_capacity((estimate as usize).min(1 << 20) + 1);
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
    exact_cost_up_to(grid, p, q, f64::INFINITY)
}

/// [`exact_cost`], except that the walk stops as soon as the running integral exceeds
/// `limit`, returning that partial sum. The terms are never negative, so the partial sums
/// never decrease, in floating point too: the result is `<= limit` exactly when
/// [`exact_cost`] is, and then it is the same number. Post-optimization only asks whether a
/// shortcut is cheaper than the stretch it replaces, and most rejected probes are rejected
/// within their first cells.
pub fn exact_cost_up_to(grid: &RiskGrid, p: Point, q: Point, limit: f64) -> Option<f64> {
    let ((u0, w0), (u1, w1)) = ends_on_map(grid, p, q)?;
    let len = p.dist(q);
    if len == 0.0 {
        return Some(0.0);
    }
    let du = u1 - u0;
    let dw = w1 - w0;
    // Breakpoints where the segment crosses a column or row line, merged in order. Each axis
    // keeps the next line it will cross as an integer and the parameter `t` of that
    // crossing, `(line - a0) / da`; only the axis (or both, at a corner) that was crossed
    // moves on. A crossing within 1e-15 of the current `t` is skipped (a rounding artefact
    // of landing on the line just crossed).
    let first = |a0: f64, da: f64| -> (f64, f64, f64) {
        if da.abs() < 1e-15 {
            return (0.0, 0.0, f64::INFINITY);
        }
        // floor(a0) + 1 or ceil(a0) - 1; `a0` lies on the map (checked above), far below
        // 2^53, so the integer round trip is exact.
        let (line, step) = if da > 0.0 {
            (floor_to_i64(a0) as f64 + 1.0, 1.0)
        } else {
            (-(floor_to_i64(-a0) as f64) - 1.0, -1.0)
        };
        let tn = (line - a0) / da;
        if tn <= 1e-15 {
            (line + step, step, (line + step - a0) / da)
        } else {
            (line, step, tn)
        }
    };
    let advance = |a0: f64, da: f64, line: &mut f64, step: f64, t: f64| -> f64 {
        *line += step;
        let tn = (*line - a0) / da;
        if tn <= t + 1e-15 {
            *line += step;
            (*line - a0) / da
        } else {
            tn
        }
    };
    let (mut line_u, step_u, mut tu) = first(u0, du);
    let (mut line_w, step_w, mut tw) = first(w0, dw);
    let mut t = 0.0;
    let mut total = 0.0;
    let w = grid.width() as i64;
    let h = grid.height() as i64;
    while t < 1.0 {
        let tn = tu.min(tw).min(1.0);
        let tm = 0.5 * (t + tn);
        let cu = floor_clamped(u0 + du * tm, w - 1);
        let cw = floor_clamped(w0 + dw * tm, h - 1);
        total += grid.risk(Cell::new(cu as u32, cw as u32)) * (tn - t) * len;
        t = tn;
        if total > limit {
            break;
        }
        if tu <= t {
            tu = advance(u0, du, &mut line_u, step_u, t);
        }
        if tw <= t {
            tw = advance(w0, dw, &mut line_w, step_w, t);
        }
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

    /// With the clearance field built, `segment_is_clear` and `segment_keeps_clearance`
    /// answer as the walks do without it, on grids from empty to dense and on segments from
    /// a fraction of a cell to across the map (some leaving it); the field decides often.
    #[test]
    fn segment_checks_with_the_clearance_field_answer_as_without_it() {
        let mut rng = crate::rng::SplitMix64::new(17);
        let (mut by_field, mut clear, mut blocked) = (0, 0, 0);
        for round in 0..300 {
            let (w, h, cs) = (60u32, 45u32, 4.0);
            let p = [0.0, 0.002, 0.01, 0.06][round % 4];
            let plain = crate::grid::scattered_no_fly_grid(&mut rng, (w, h, cs), p, |_| 0.3);
            let with = plain.clone();
            let field = with.clearance_field();
            assert!(plain.clearance_field_if_built().is_none());
            for _ in 0..30 {
                let a = Point::new(rng.range_f64(-2.0, 242.0), rng.range_f64(-2.0, 182.0));
                let len = [0.3, 3.0, 20.0, 200.0][rng.below(4) as usize];
                let phi = rng.range_f64(-3.2, 3.2);
                let b = Point::new(a.x_m + len * phi.cos(), a.y_m + len * phi.sin());
                let want = segment_is_clear(&plain, a, b);
                assert_eq!(segment_is_clear(&with, a, b), want, "{a:?} {b:?}");
                if with.clear_within(field, a.lerp(b, 0.5), half_extent(a, b)) {
                    by_field += 1;
                }
                for c in [0.5, 3.0] {
                    assert_eq!(
                        segment_keeps_clearance(&with, a, b, c),
                        segment_keeps_clearance(&plain, a, b, c),
                        "{a:?} {b:?} c {c}"
                    );
                }
                if want {
                    clear += 1;
                } else {
                    blocked += 1;
                }
            }
        }
        assert!(
            by_field > 500 && clear > 1000 && blocked > 1000,
            "{by_field} by the field, {clear} clear, {blocked} blocked"
        );
    }

    fn touched(g: &RiskGrid, p: Point, q: Point) -> Vec<Cell> {
        let mut v = vec![];
        for_each_touched_cell(g, p, q, |c| {
            v.push(c);
            true
        });
        v
    }

    /// The touched-cell walk as it was first written (boxed range iterators per column),
    /// kept as the reference for the allocation-free loops.
    fn touched_reference(grid: &RiskGrid, p: Point, q: Point) -> (bool, Vec<Cell>) {
        let (u0, w0) = to_uw(grid, p);
        let (u1, w1) = to_uw(grid, q);
        let (wd, hd) = (grid.width() as f64, grid.height() as f64);
        let out = |u: f64, w: f64| {
            u < -TOUCH_EPS || w < -TOUCH_EPS || u > wd + TOUCH_EPS || w > hd + TOUCH_EPS
        };
        if out(u0, w0) || out(u1, w1) {
            return (false, vec![]);
        }
        let (du, dw) = (u1 - u0, w1 - w0);
        let c_first = (u0.min(u1) - TOUCH_EPS).floor() as i64;
        let c_last = (u0.max(u1) + TOUCH_EPS).floor() as i64;
        let cols: Box<dyn Iterator<Item = i64>> = if du >= 0.0 {
            Box::new(c_first..=c_last)
        } else {
            Box::new((c_first..=c_last).rev())
        };
        let mut v = vec![];
        for c in cols {
            if c < 0 || c >= grid.width() as i64 {
                continue;
            }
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
            let (wa, wb) = (w0 + dw * t0, w0 + dw * t1);
            let r_first = (wa.min(wb) - TOUCH_EPS).floor() as i64;
            let r_last = (wa.max(wb) + TOUCH_EPS).floor() as i64;
            let rows: Box<dyn Iterator<Item = i64>> = if dw >= 0.0 {
                Box::new(r_first..=r_last)
            } else {
                Box::new((r_first..=r_last).rev())
            };
            for r in rows {
                if r >= 0 && r < grid.height() as i64 {
                    v.push(Cell::new(c as u32, r as u32));
                }
            }
        }
        (true, v)
    }

    /// `on_map_range` visits what the loop over `floor(lo)..=floor(hi)` that skips indices
    /// off the map visits, for every kind of input.
    #[test]
    fn on_map_range_equals_the_floor_loop() {
        let mut rng = crate::rng::SplitMix64::new(11);
        let special = [
            0.0,
            -0.0,
            -1e-9,
            1e-9,
            -1.0,
            1.0,
            -0.5,
            2.0,
            2.999_999_999,
            3.0,
            f64::NAN,
            f64::NEG_INFINITY,
            f64::INFINITY,
            -1e300,
            1e300,
        ];
        let mut xs: Vec<f64> = special.to_vec();
        for _ in 0..3000 {
            xs.push(rng.range_f64(-4.0, 8.0));
            xs.push(rng.below(9) as f64 - 3.0 + [0.0, 1e-9, -1e-9][rng.below(3) as usize]);
        }
        for n in [1i64, 3, 5] {
            for (i, &lo) in xs.iter().enumerate() {
                // A few partners per value, `hi >= lo` as the walks ask (and NaN).
                for &hi in xs.iter().skip(i % 97).step_by(97).take(40) {
                    if hi < lo {
                        continue;
                    }
                    // (NaN bounds are 0 through `floor_to_i64`; the loop's far ends are cut
                    // at -10 and n + 10, which the filter drops anyway.)
                    let (from, to) = (floor_to_i64(lo).max(-10), floor_to_i64(hi).min(n + 10));
                    let want: Vec<i64> = (from..=to).filter(|c| (0..n).contains(c)).collect();
                    let got: Vec<i64> =
                        on_map_range(lo, hi, n).map_or(vec![], |(a, b)| (a..=b).collect());
                    assert_eq!(got, want, "lo {lo:e} hi {hi:e} n {n}");
                }
            }
        }
    }

    #[test]
    fn touched_cells_match_the_reference_walk() {
        let g = RiskGrid::uniform(12, 9, 2.5, 0.5).unwrap();
        let mut rng = crate::rng::SplitMix64::new(7);
        // Random points, points on cell lines and corners (where the tolerance matters),
        // and points just outside the map.
        let coord = |rng: &mut crate::rng::SplitMix64, max: f64| match rng.below(3) {
            0 => rng.range_f64(-0.5, max + 0.5),
            1 => (rng.below((max / 2.5) as u64 + 1) as f64) * 2.5,
            _ => rng.below((max / 2.5) as u64) as f64 * 2.5 + 1.25,
        };
        for _ in 0..20_000 {
            let p = Point::new(coord(&mut rng, 30.0), coord(&mut rng, 22.5));
            let q = Point::new(coord(&mut rng, 30.0), coord(&mut rng, 22.5));
            let (ok, want) = touched_reference(&g, p, q);
            let mut got = vec![];
            let ok2 = for_each_touched_cell(&g, p, q, |c| {
                got.push(c);
                true
            });
            assert_eq!((ok2, &got), (ok, &want), "{p:?} -> {q:?}");
        }
    }

    /// The cost walk as it was first written: both axes' next crossing recomputed from the
    /// current point at every step. The reference for the walk that keeps each axis's next
    /// line as a counter.
    fn exact_cost_reference(grid: &RiskGrid, p: Point, q: Point) -> Option<f64> {
        let ((u0, w0), (u1, w1)) = ends_on_map(grid, p, q)?;
        let len = p.dist(q);
        if len == 0.0 {
            return Some(0.0);
        }
        let (du, dw) = (u1 - u0, w1 - w0);
        let next_t = |a0: f64, da: f64, t: f64| -> f64 {
            if da.abs() < 1e-15 {
                return f64::INFINITY;
            }
            let a = a0 + da * t;
            let nxt = if da > 0.0 {
                a.floor() + 1.0
            } else {
                -((-a).floor()) - 1.0
            };
            let tn = (nxt - a0) / da;
            if tn <= t + 1e-15 {
                (if da > 0.0 { nxt + 1.0 } else { nxt - 1.0 } - a0) / da
            } else {
                tn
            }
        };
        let (mut t, mut total) = (0.0, 0.0);
        let (w, h) = (grid.width() as i64, grid.height() as i64);
        while t < 1.0 {
            let tn = next_t(u0, du, t).min(next_t(w0, dw, t)).min(1.0);
            let tm = 0.5 * (t + tn);
            let cu = ((u0 + du * tm).floor() as i64).clamp(0, w - 1);
            let cw = ((w0 + dw * tm).floor() as i64).clamp(0, h - 1);
            total += grid.risk(Cell::new(cu as u32, cw as u32)) * (tn - t) * len;
            t = tn;
        }
        Some(total)
    }

    /// The counter walk gives the reference walk's cost: bit for bit on almost every
    /// segment, and within rounding (1e-12 relative) on the few whose crossings fall within
    /// an ulp of each other (corners), on random segments, segments along cell lines and
    /// through corners, and segments from outside the map.
    #[test]
    fn cost_walk_matches_the_reference_walk() {
        let (w, h) = (40u32, 30u32);
        let mut rng = crate::rng::SplitMix64::new(19);
        let vals: Vec<f32> = (0..w * h).map(|_| rng.range_f64(0.0, 1.0) as f32).collect();
        let g = RiskGrid::new(w, h, 2.5, 0.01, vals).unwrap();
        let coord = |rng: &mut crate::rng::SplitMix64, max: f64| match rng.below(4) {
            0 => rng.range_f64(-0.5, max + 0.5),
            1 => (rng.below((max / 2.5) as u64 + 1) as f64) * 2.5,
            2 => rng.below((max / 2.5) as u64) as f64 * 2.5 + 1.25,
            _ => rng.range_f64(0.0, max),
        };
        let (mut same_bits, mut n) = (0usize, 0usize);
        for _ in 0..50_000 {
            let p = Point::new(coord(&mut rng, 100.0), coord(&mut rng, 75.0));
            let q = Point::new(coord(&mut rng, 100.0), coord(&mut rng, 75.0));
            let want = exact_cost_reference(&g, p, q);
            let got = exact_cost(&g, p, q);
            match (got, want) {
                (Some(a), Some(b)) => {
                    n += 1;
                    same_bits += usize::from(a.to_bits() == b.to_bits());
                    assert!(
                        (a - b).abs() <= 1e-12 * b.max(1.0),
                        "{p:?} -> {q:?}: {a} against {b}"
                    );
                }
                (a, b) => assert_eq!(a, b, "{p:?} -> {q:?}"),
            }
        }
        assert!(n > 10_000, "{n} segments on the map");
        assert!(same_bits * 100 >= n * 99, "{same_bits} of {n} bit for bit");
    }

    /// The bounded walk decides `cost <= limit` exactly as the full one, and returns the
    /// full cost whenever that holds.
    #[test]
    fn bounded_cost_decides_like_the_full_cost() {
        let mut rng = crate::rng::SplitMix64::new(11);
        let mut g = RiskGrid::uniform(15, 11, 5.0, 0.5).unwrap();
        for y in 0..11 {
            for x in 0..15 {
                g.set(Cell::new(x, y), rng.range_f64(0.01, 0.99) as f32)
                    .unwrap();
            }
        }
        let mut stopped_early = 0;
        for _ in 0..5_000 {
            let p = Point::new(rng.range_f64(0.0, 75.0), rng.range_f64(0.0, 55.0));
            let q = Point::new(rng.range_f64(0.0, 75.0), rng.range_f64(0.0, 55.0));
            let full = exact_cost(&g, p, q).unwrap();
            for limit in [full, full * rng.range_f64(0.0, 2.0), full * 0.5, 0.0] {
                let b = exact_cost_up_to(&g, p, q, limit).unwrap();
                assert_eq!(b <= limit, full <= limit, "{p:?} -> {q:?}, limit {limit}");
                if full <= limit {
                    assert_eq!(b, full);
                } else if b < full {
                    stopped_early += 1;
                }
            }
        }
        assert!(
            stopped_early > 1000,
            "the walk never stopped early: {stopped_early}"
        );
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
