//! Post-optimization by line-of-sight shortcuts (paper Alg. 2).
//!
//! The walk follows Alg. 2: an anchor `j` and a probe `k` (starting two nodes ahead). When the
//! straight segment `LOS(x_j, x_k)` costs no more than the path it would replace and touches
//! no no-fly cell, it replaces that stretch, with interpolated nodes inserted at the map's
//! resolution (so later anchors can start from them, as in the paper's Fig. 3), and `k` moves
//! on; otherwise `j` moves on. Total cost never increases and the endpoints stay.
//!
//! Two differences from the paper, both measured in `docs/benchmarks.md`:
//! - safety: a shortcut must not touch a no-fly cell anywhere along it (every cell it passes
//!   through, corners included), not only at its sampled points;
//! - cost: by default the exact risk integral along the segment ([`LosCost::Exact`]), which
//!   equals Eq. 9 on grid moves; [`LosCost::Sampled`] is the paper's interpolation.

use serde::{Deserialize, Serialize};

use crate::grid::{Point, RiskGrid};
use crate::los;
use crate::path::Polyline;

/// How a line-of-sight segment is costed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum LosCost {
    /// Exact integral of the piecewise-constant risk along the segment.
    #[default]
    Exact,
    /// The paper's trapezoidal rule over points interpolated at the cell size.
    Sampled,
}

fn piece_cost(grid: &RiskGrid, a: Point, b: Point, mode: LosCost) -> Option<f64> {
    piece_cost_up_to(grid, a, b, mode, f64::INFINITY)
}

/// [`piece_cost`], except that the exact walk may stop once over `limit`
/// ([`los::exact_cost_up_to`]): the result is `<= limit` exactly when the full cost is.
fn piece_cost_up_to(grid: &RiskGrid, a: Point, b: Point, mode: LosCost, limit: f64) -> Option<f64> {
    match mode {
        LosCost::Exact => los::exact_cost_up_to(grid, a, b, limit),
        LosCost::Sampled => los::sampled_cost(grid, a, b, grid.cell_size_m()),
    }
}

/// Post-optimizes a path given as points (normally the cell centres of a grid path).
/// Returns a polyline whose exact cost is <= the input's, with the same endpoints.
pub fn post_optimize(grid: &RiskGrid, points: &[Point], mode: LosCost) -> Polyline {
    post_optimize_with_clearance(grid, points, mode, 0.0)
}

/// [`post_optimize`] where a shortcut must also keep `clearance_m` metres of room from
/// no-fly cells on both sides ([`los::segment_keeps_clearance`]), so that a curve smoothed
/// with the same clearance can follow it and a vehicle tracking that curve with some error
/// still misses the cells. The paper's shortcuts may pass a no-fly corner at any distance
/// above zero; the cost of the room is measured in `docs/dubins.md`.
pub fn post_optimize_with_clearance(
    grid: &RiskGrid,
    points: &[Point],
    mode: LosCost,
    clearance_m: f64,
) -> Polyline {
    let original = Polyline::new(grid, simplify_collinear(points));
    let pts = post_optimize_points_with(grid, points, mode, clearance_m);
    let optimized = Polyline::new(grid, simplify_collinear(&pts));
    match (optimized, original) {
        // The sampled (paper) cost can misjudge a shortcut; never hand back a path whose true
        // cost is higher than the input's.
        (Some(o), Some(orig)) if o.cost > orig.cost + 1e-9 * orig.cost.max(1.0) => orig,
        (Some(o), _) => o,
        (None, Some(orig)) => orig,
        (None, None) => Polyline {
            points: points.to_vec(),
            cost: f64::INFINITY,
            length_m: 0.0,
        },
    }
}

/// Alg. 2 on a point list; keeps interpolated points (not simplified).
pub fn post_optimize_points(grid: &RiskGrid, points: &[Point], mode: LosCost) -> Vec<Point> {
    post_optimize_points_with(grid, points, mode, 0.0)
}

fn post_optimize_points_with(
    grid: &RiskGrid,
    points: &[Point],
    mode: LosCost,
    clearance_m: f64,
) -> Vec<Point> {
    let mut pts: Vec<Point> = points.to_vec();
    if pts.len() < 3 {
        return pts;
    }
    // costs[i] = cost of the piece pts[i] -> pts[i+1].
    let mut costs: Vec<f64> = match pts
        .windows(2)
        .map(|w| piece_cost(grid, w[0], w[1], mode))
        .collect::<Option<Vec<f64>>>()
    {
        Some(c) => c,
        None => return pts,
    };
    let step = grid.cell_size_m();
    let mut j = 0usize;
    let mut k = 2usize;
    while j + 1 < pts.len() && k < pts.len() {
        if k < j + 2 {
            k = j + 2;
            continue;
        }
        let (a, b) = (pts[j], pts[k]);
        let seg_cost: f64 = costs[j..k].iter().sum();
        // Small slack for rounding so that exactly-equal straight runs are merged.
        let limit = seg_cost + 1e-9 * seg_cost.max(1.0);
        // The cost test first: it rejects most probes, and (exact cost) within a few cells,
        // before the safety walks run; both must pass, so the order changes no decision.
        let cheap_enough = piece_cost_up_to(grid, a, b, mode, limit).is_some_and(|c| c <= limit);
        let accepted = cheap_enough && los::segment_keeps_clearance(grid, a, b, clearance_m);
        if accepted {
            // Replace pts[j+1..k] by points interpolated along a -> b.
            let len = a.dist(b);
            let m = ((len / step).ceil() as usize).max(1);
            let inner: Vec<Point> = (1..m).map(|i| a.lerp(b, i as f64 / m as f64)).collect();
            let mut inner_costs = Vec::with_capacity(m);
            let mut prev = a;
            let mut ok = true;
            for &p in inner.iter().chain(std::iter::once(&b)) {
                match piece_cost(grid, prev, p, mode) {
                    Some(c) => inner_costs.push(c),
                    None => ok = false,
                }
                prev = p;
            }
            if !ok {
                j += 1;
                continue;
            }
            let n_inner = inner.len();
            pts.splice(j + 1..k, inner);
            costs.splice(j..k, inner_costs);
            // Alg. 2 line 7: k now indexes the old x_k in the updated path, then moves on.
            k = j + n_inner + 1 + 1;
        } else {
            j += 1;
        }
    }
    pts
}

/// Drops interior points where the path goes straight on (within a tiny tolerance).
/// With the exact cost this leaves cost and length unchanged.
pub fn simplify_collinear(points: &[Point]) -> Vec<Point> {
    simplify_collinear_indices(points)
        .into_iter()
        .map(|i| points[i])
        .collect()
}

/// The indices of the points [`simplify_collinear`] keeps, in order: callers that know
/// something of each input point (which segment of an older path it starts) keep it.
pub fn simplify_collinear_indices(points: &[Point]) -> Vec<usize> {
    if points.len() < 3 {
        return (0..points.len()).collect();
    }
    let mut out = Vec::with_capacity(points.len());
    out.push(0);
    for i in 1..points.len() - 1 {
        let a = points[out.last().copied().unwrap_or(0)];
        let b = points[i];
        let c = points[i + 1];
        let cross = (b.x_m - a.x_m) * (c.y_m - a.y_m) - (b.y_m - a.y_m) * (c.x_m - a.x_m);
        let dot = (b.x_m - a.x_m) * (c.x_m - b.x_m) + (b.y_m - a.y_m) * (c.y_m - b.y_m);
        // |cross| <= 1e-9 |ab| |bc|, squared: no square roots.
        let scale2 = a.dist2(b) * b.dist2(c);
        let straight = scale2 == 0.0 || (cross * cross <= 1e-18 * scale2 && dot > 0.0);
        if !straight {
            out.push(i);
        }
    }
    out.push(points.len() - 1);
    // Remove zero-length pieces (shorter than 1e-12 m).
    out.dedup_by(|a, b| points[*a].dist2(points[*b]) < 1e-24);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Cell;
    use crate::search::{Budget, PlanOptions, plan};

    /// Alg. 2 written plainly (safety walk first, then the full cost of every probe), the
    /// reference for the cheaper test order and the bounded cost walk of
    /// `post_optimize_points_with`.
    fn reference_points(g: &RiskGrid, points: &[Point], mode: LosCost, c: f64) -> Vec<Point> {
        let mut pts = points.to_vec();
        if pts.len() < 3 {
            return pts;
        }
        let mut costs: Vec<f64> = pts
            .windows(2)
            .map(|w| piece_cost(g, w[0], w[1], mode).unwrap())
            .collect();
        let (mut j, mut k) = (0usize, 2usize);
        while j + 1 < pts.len() && k < pts.len() {
            if k < j + 2 {
                k = j + 2;
                continue;
            }
            let (a, b) = (pts[j], pts[k]);
            let seg: f64 = costs[j..k].iter().sum();
            let ok = los::segment_keeps_clearance(g, a, b, c)
                && piece_cost(g, a, b, mode).is_some_and(|x| x <= seg + 1e-9 * seg.max(1.0));
            if !ok {
                j += 1;
                continue;
            }
            let m = ((a.dist(b) / g.cell_size_m()).ceil() as usize).max(1);
            let inner: Vec<Point> = (1..m).map(|i| a.lerp(b, i as f64 / m as f64)).collect();
            let mut prev = a;
            let mut ic = vec![];
            for &p in inner.iter().chain(std::iter::once(&b)) {
                ic.push(piece_cost(g, prev, p, mode).unwrap());
                prev = p;
            }
            let n = inner.len();
            pts.splice(j + 1..k, inner);
            costs.splice(j..k, ic);
            k = j + n + 2;
        }
        pts
    }

    #[test]
    fn same_points_as_the_plain_alg2() {
        let mut rng = crate::rng::SplitMix64::new(5);
        let mut compared = 0;
        for case in 0..40 {
            let (w, h) = (30 + rng.below(30) as u32, 20 + rng.below(30) as u32);
            let mut g = RiskGrid::uniform(w, h, 5.0, 0.3).unwrap();
            for y in 0..h {
                for x in 0..w {
                    let v = if rng.below(9) == 0 {
                        1.0
                    } else {
                        rng.range_f64(0.02, 0.9)
                    };
                    g.set(Cell::new(x, y), v as f32).unwrap();
                }
            }
            let (s, t) = (Cell::new(0, 0), Cell::new(w - 1, h - 1));
            g.set(s, 0.1).unwrap();
            g.set(t, 0.1).unwrap();
            let Ok(p) = plan(&g, s, t, &PlanOptions::default(), &Budget::unlimited()) else {
                continue;
            };
            let wps = p.waypoints(&g);
            for mode in [LosCost::Exact, LosCost::Sampled] {
                for c in [0.0, 1.0] {
                    let got = post_optimize_points_with(&g, &wps, mode, c);
                    let want = reference_points(&g, &wps, mode, c);
                    assert_eq!(got, want, "case {case}, {mode:?}, clearance {c}");
                    compared += 1;
                }
            }
        }
        assert!(compared >= 80, "only {compared} paths compared");
    }

    #[test]
    fn shortcut_on_uniform_map_is_straight() {
        let g = RiskGrid::uniform(20, 20, 5.0, 0.3).unwrap();
        let p = plan(
            &g,
            Cell::new(0, 0),
            Cell::new(19, 7),
            &PlanOptions::default(),
            &Budget::unlimited(),
        )
        .unwrap();
        let po = post_optimize(&g, &p.waypoints(&g), LosCost::Exact);
        assert_eq!(po.points.len(), 2);
        assert!(po.cost <= p.cost + 1e-9);
        let direct = g
            .cell_center(Cell::new(0, 0))
            .dist(g.cell_center(Cell::new(19, 7)));
        assert!((po.length_m - direct).abs() < 1e-9);
    }

    /// A 10 x 10 map with a wall in column 5 from row 3 down that the straight line from the
    /// bottom-left to the bottom-right corner would cross, and the riskA* path round it.
    fn wall(cell_size_m: f64) -> (RiskGrid, crate::path::GridPath) {
        let mut g = RiskGrid::uniform(10, 10, cell_size_m, 0.2).unwrap();
        for y in 3..10 {
            g.set(Cell::new(5, y), 1.0).unwrap();
        }
        let p = plan(
            &g,
            Cell::new(0, 9),
            Cell::new(9, 9),
            &PlanOptions::default(),
            &Budget::unlimited(),
        )
        .unwrap();
        (g, p)
    }

    #[test]
    fn never_crosses_no_fly_corners() {
        let (g, p) = wall(1.0);
        for mode in [LosCost::Exact, LosCost::Sampled] {
            let po = post_optimize(&g, &p.waypoints(&g), mode);
            assert!(po.is_clear(&g));
            assert!(po.cost <= p.cost + 1e-9, "{mode:?}");
            assert_eq!(po.points[0], p.waypoints(&g)[0]);
            assert_eq!(po.points.last(), p.waypoints(&g).last());
        }
    }
    /// With a clearance, every shortcut keeps it (the segment and its parallels are clear),
    /// the cost never rises above the grid path's, and the paper's shortcut that passes the
    /// obstacle's corner closer than the clearance is not taken.
    #[test]
    fn shortcuts_keep_the_clearance() {
        let (g, p) = wall(5.0);
        let w = p.waypoints(&g);
        let paper = post_optimize(&g, &w, LosCost::Exact);
        let close = |pl: &Polyline, c: f64| {
            pl.points
                .windows(2)
                .any(|s| !los::segment_keeps_clearance(&g, s[0], s[1], c))
        };
        assert!(close(&paper, 1.0), "the paper's path keeps 1 m: no case");
        let ours = post_optimize_with_clearance(&g, &w, LosCost::Exact, 1.0);
        assert!(!close(&ours, 1.0));
        assert!(ours.cost <= p.cost + 1e-9);
        assert!(ours.cost >= paper.cost - 1e-9);
        assert_eq!(ours.points[0], w[0]);
        assert_eq!(ours.points.last(), w.last());
        assert_eq!(
            post_optimize_with_clearance(&g, &w, LosCost::Exact, 0.0).points,
            paper.points
        );
    }
}
