//! Borderland (paper Sec. 4.2, Alg. 3): repair only the stretches of the current path that a
//! risk-map change touches, by going round the changed area along its border.
//!
//! Our reading of Alg. 3 on a grid (see `shared/design/borderland.md`):
//! - **The path** is the polyline the UAV flies ([`CurrentPath`]); the check runs on the
//!   closed cells each of its segments touches (the same "touch" as the safety check of
//!   post-optimization, so a diagonal that grazes a new no-fly corner is caught).
//! - **Check (lines 2-7)**: a segment is *affected* when it touches a cell with M_diff = 1.
//!   A maximal run of affected segments is one stretch `S[x_a, x_b]`; its ends `p_in` and
//!   `p_out` are the polyline points just before and after the run (their cells are not in
//!   M_diff, except the position and the goal). Runs that touch the same changed area (the
//!   8-connected component of M_diff = 1 cells, found by flood fill) are merged into one.
//! - **Circumnavigate (line 13)**: riskA* from `p_in` to `p_out` restricted to the *border
//!   land*: the flyable cells within `ring_width` rings outside the area, plus the old
//!   stretch's own cells outside it. A shortest path there is the cheaper of the two ways
//!   round, at a cost proportional to the area's perimeter.
//! - **Escape (lines 9-11)**: when the position is inside the area, a breadth-first search
//!   finds the nearest `x_esc` outside it and its cells join the border land, so the search
//!   leaves the area through `x_esc`. (The goal inside the area is handled the same way.)
//! - **Reduce the area (lines 15-16)**, when the ring is cut (the area touches obstacles or
//!   the map edge) and the area has no no-fly cell: keep in the area only cells whose risk is
//!   above a threshold that rises step by step through the area's risk quantiles, and retry;
//!   in the limit the area is empty and the old stretch itself is allowed (paper Fig. 6).
//! - **No-fly (lines 17-18)**: riskA* between the ends inside a window round the area that
//!   doubles until a path exists or the window is the whole map.
//! - **Discard (lines 22-25)**: the old stretch is kept when its cost on the new map is no
//!   higher than the candidate's *and* it touches no no-fly cell: an old stretch through a new
//!   no-fly cell always goes.
//! - **Reconstruct and simplify (31-32)**: candidates are post-optimized on their own (the
//!   rest of the path was optimized already) and spliced in.
//! - **Guarantees**: the returned polyline is checked to touch no no-fly cell; when some
//!   stretch has no local repair (or the spliced path fails that check), a full riskA* from
//!   the position replaces it ([`Outcome::Fallback`]); [`Outcome::NoSolution`] only when that
//!   finds no path either.
//!
//! Borderland keeps no state between repairs: the [`BorderlandWorkspace`] only holds reusable
//! arrays (a [`Searcher`] and two `u32` stamps per cell) so that a repair allocates nothing
//! in proportion to the map, and, for the repairs of one map change, the change's
//! [`RepairMemo`] when the caller shares one ([`BorderlandWorkspace::share`]): the local
//! searches and post-optimized stretches that another UAV's repair already computed on this
//! grid are taken from it, with the same answers (`crate::memo`).

use std::collections::HashMap;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::delta::{DiffMap, N8};
use crate::grid::{Cell, Point, RiskGrid};
use crate::los;
use crate::memo::{RegionKey, RepairMemo, SearchAnswer};
use crate::path::GridPath;
use crate::path::{Polyline, polyline_metrics};
use crate::postopt::{post_optimize_with_clearance, simplify_collinear_indices};
use crate::repair::{
    Branch, CurrentPath, FullResult, Outcome, Prepared, RepairError, RepairOptions, RepairReport,
    Repaired, StretchReport, finish_full, full_replan, map_plan_error, path_is_clear,
    prepare_segments,
};
use crate::search::{Budget, FnRegion, PlanError, Region, Searcher, Window};

/// Tuning of Borderland.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BorderlandOptions {
    /// Rings of cells round the changed area that the circumnavigation may use (1 = the
    /// contour only; 2 gives room on jagged contours).
    pub ring_width: u32,
    /// Threshold steps of "reduce the area" (the last step empties the area).
    pub reduce_steps: u32,
    /// First margin, in cells, of the no-fly window search (doubled on failure).
    pub window_margin: u32,
    /// Beyond the paper: also run a riskA* in a window round the area and the stretch
    /// (through the area, at its new costs) and keep the cheaper candidate. Off = Alg. 3 only.
    pub refine: bool,
    /// Margin of that window, as a fraction of the area's extent (at least `window_margin`).
    pub refine_margin: f64,
}

impl Default for BorderlandOptions {
    fn default() -> Self {
        Self {
            ring_width: 2,
            reduce_steps: 6,
            window_margin: 8,
            refine: true,
            refine_margin: 0.25,
        }
    }
}

/// Reusable arrays of Borderland (see the module docs).
#[derive(Debug, Default)]
pub struct BorderlandWorkspace {
    pub(crate) searcher: Searcher,
    /// `area[i] == id` when cell `i` belongs to the area of stretch `id`.
    area: Vec<u32>,
    next_area: u32,
    /// `region[i] == region_gen` when cell `i` may be used by the current local search.
    region: Vec<u32>,
    region_gen: u32,
    /// Answers shared with the other repairs of the current map change, when the caller
    /// handed them over ([`Self::share`]).
    shared: Option<Arc<RepairMemo>>,
}

impl BorderlandWorkspace {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn memory_bytes(&self) -> usize {
        self.searcher.memory_bytes() + self.area.capacity() * 4 + self.region.capacity() * 4
    }
    /// Hands this workspace the memo of the map change about to be repaired (`None` after
    /// it). Repairs on a grid the memo was not made for ignore it.
    pub fn share(&mut self, memo: Option<Arc<RepairMemo>>) {
        self.shared = memo;
    }
    /// The memo handed over by [`Self::share`], for the rest of the repair (smoothing).
    pub fn shared(&self) -> Option<&Arc<RepairMemo>> {
        self.shared.as_ref()
    }
    fn prepare(&mut self, n: usize) {
        if self.area.len() != n {
            self.area = vec![0; n];
            self.region = vec![0; n];
            self.next_area = 0;
            self.region_gen = 0;
        }
        if self.next_area > u32::MAX - 1_000_000 {
            self.area.fill(0);
            self.next_area = 0;
        }
    }
    fn new_area_id(&mut self) -> u32 {
        self.next_area += 1;
        self.next_area
    }
    fn new_region(&mut self) -> u32 {
        if self.region_gen == u32::MAX {
            self.region.fill(0);
            self.region_gen = 0;
        }
        self.region_gen += 1;
        self.region_gen
    }
}

/// One stretch to repair: polyline segments `first..=last` and the cells of its area.
#[derive(Debug)]
struct Stretch {
    first: usize,
    last: usize,
    id: u32,
    cells: Vec<u32>,
}

/// Borderland repair of `path` (from the UAV's position on) after the map became `grid`,
/// with differential map `diff`.
pub fn repair(
    ws: &mut BorderlandWorkspace,
    grid: &RiskGrid,
    diff: &DiffMap,
    path: &CurrentPath,
    goal: Cell,
    opts: &RepairOptions,
    budget: &Budget<'_>,
) -> Result<Repaired, RepairError> {
    let prep = prepare_segments(grid, path, goal)?;
    let (pos, pos_cell, old_cost) = (prep.pos, prep.pos_cell, prep.old_cost);
    let mut report = RepairReport::new(old_cost, prep.old_valid());
    if grid.is_no_fly(goal) {
        report.outcome = Outcome::NoSolution;
        return Ok(Repaired { path: None, report });
    }
    let unchanged = |report: &mut RepairReport| {
        report.new_cost = Some(old_cost);
        report.outcome = Outcome::Unchanged;
        Ok(Repaired {
            // As `Polyline::new` would measure it: the same terms summed in the same order.
            path: Some(Polyline {
                points: path.points.clone(),
                cost: old_cost,
                length_m: prep.old_length_m,
            }),
            report: report.clone(),
        })
    };
    // Points at most one cell apart (collinear, so geometry and cost are those of the path):
    // stretches then end next to the changed area even on long post-optimized segments.
    let (dense, origin) = densify(&path.points, grid.cell_size_m());
    let pts = &dense;
    if pts.len() < 2 {
        return unchanged(&mut report);
    }
    let n = grid.len();
    ws.prepare(n);
    let memo = ws.shared.clone().filter(|m| m.is_for(grid));
    let memo = memo.as_deref();
    let w = grid.width() as usize;
    let idx = |c: Cell| c.y as usize * w + c.x as usize;

    // Check (lines 2-7): affected segments and the M_diff cells each touches, segment `i`'s
    // in `touched[start[i]..start[i + 1]]` (one list for all, not one per segment).
    let nseg = pts.len() - 1;
    let mut touched: Vec<u32> = Vec::new();
    let mut start: Vec<u32> = vec![0; nseg + 1];
    if let Some(bb) = diff.increased_bbox() {
        // M_diff = 1 only inside the box of its raised cells: a segment whose cells (within
        // a cell of its ends' cells) all lie outside it touches none, and is not walked. The
        // pieces of a path segment lie in its box, so a segment that cannot reach the box
        // rules out all of its pieces at once.
        let may: Vec<bool> = path
            .points
            .windows(2)
            .map(|s| los::may_touch_box(grid, s[0], s[1], bb))
            .collect();
        for (i, s) in pts.windows(2).enumerate() {
            start[i] = touched.len() as u32;
            if !may[origin[i] as usize] || !los::may_touch_box(grid, s[0], s[1], bb) {
                continue;
            }
            los::for_each_touched_cell(grid, s[0], s[1], |c| {
                if diff.contains(c) {
                    touched.push(idx(c) as u32);
                }
                true
            });
        }
        start[nseg] = touched.len() as u32;
    }
    let touches = |i: usize| start[i] != start[i + 1];
    // Runs of affected segments, merged when they touch the same area.
    let mut stretches: Vec<Stretch> = Vec::new();
    let mut i = 0;
    while i < nseg {
        if !touches(i) {
            i += 1;
            continue;
        }
        let first = i;
        while i < nseg && touches(i) {
            i += 1;
        }
        let last = i - 1;
        let seeds = &touched[start[first] as usize..start[last + 1] as usize];
        // Does this run touch the area of an earlier stretch? Then it is merged with the
        // earliest one it touches and every stretch after it, so that no area is claimed by
        // two stretches (a run can touch an early stretch's area and a later one's, in
        // either order).
        let earliest = seeds
            .iter()
            .filter_map(|&s| {
                let a = ws.area[s as usize];
                stretches.iter().position(|st| st.id == a)
            })
            .min();
        let mut st = match earliest {
            Some(j) => {
                let mut merged = stretches.drain(j..).collect::<Vec<_>>();
                let mut base = merged.remove(0);
                for m in merged {
                    for &c in &m.cells {
                        ws.area[c as usize] = base.id;
                    }
                    base.cells.extend(m.cells);
                }
                base.last = last;
                base
            }
            None => Stretch {
                first,
                last,
                id: ws.new_area_id(),
                cells: Vec::new(),
            },
        };
        flood_fill(ws, memo, grid, diff, seeds, &mut st, &mut report);
        stretches.push(st);
    }
    report.segments_found = stretches.len();
    if stretches.is_empty() {
        return unchanged(&mut report);
    }
    // Widen each stretch along the path by a margin proportional to its area (never into its
    // neighbours), so that the new stretch can leave the old path before the area and
    // post-optimization can smooth the joins.
    let n_seg = pts.len() - 1;
    let mut prev_end: Option<usize> = None;
    for k in 0..stretches.len() {
        let ext = area_extent(grid, &stretches[k].cells);
        let e = (opts.borderland.window_margin as usize)
            .max((ext as f64 * opts.borderland.refine_margin) as usize);
        let lo = prev_end.map_or(0, |p| p + 1);
        let hi = stretches.get(k + 1).map_or(n_seg - 1, |nx| nx.first - 1);
        let st = &mut stretches[k];
        st.first = st.first.saturating_sub(e).max(lo).min(st.first);
        st.last = (st.last + e).min(hi).max(st.last);
        prev_end = Some(st.last);
    }

    // Repair each stretch; pieces[k] replaces points first..=last+1 of stretch k.
    let mut pieces: Vec<(usize, usize, Polyline)> = Vec::new();
    let mut need_fallback = false;
    for st in &stretches {
        let v_in = pts[st.first];
        let v_out = pts[st.last + 1];
        let c_in = if st.first == 0 {
            pos_cell
        } else {
            grid.cell_at(v_in)
                .ok_or(RepairError::PathOutside { index: st.first })?
        };
        let c_out = grid
            .cell_at(v_out)
            .ok_or(RepairError::PathOutside { index: st.last + 1 })?;
        let old_pts = &pts[st.first..=st.last + 1];
        // Its cost only matters while it can still be flown: a stretch through a no-fly cell
        // is replaced whatever the new one costs, and is not walked a second time for a cost.
        let old_clear = path_is_clear(grid, old_pts);
        let old_seg_cost = if old_clear {
            polyline_metrics(grid, old_pts).map_or(f64::INFINITY, |m| m.0)
        } else {
            f64::INFINITY
        };
        let has_no_fly = st.cells.iter().any(|&c| grid.is_no_fly_at(c as usize));
        let mut srep = StretchReport {
            first_segment: st.first,
            last_segment: st.last,
            area_cells: st.cells.len(),
            area_has_no_fly: has_no_fly,
            branch: Branch::None,
            replaced: false,
            old_cost: old_seg_cost,
            old_clear,
            raw_cost: None,
            new_cost: None,
        };
        let found = find_candidate(
            ws,
            memo,
            grid,
            st,
            old_pts,
            c_in,
            c_out,
            has_no_fly,
            opts,
            budget,
            &mut report,
        )?;
        let candidate = found.and_then(|(branch, cells)| {
            srep.branch = branch;
            let mut piece_pts: Vec<Point> = Vec::with_capacity(cells.len() + 2);
            piece_pts.push(v_in);
            piece_pts.extend(cells.iter().map(|&c| grid.cell_center(c)));
            piece_pts.push(v_out);
            piece_pts.dedup_by(|a, b| a.dist(*b) < 1e-12);
            srep.raw_cost = polyline_metrics(grid, &piece_pts).map(|m| m.0);
            let make = |piece_pts: &[Point]| {
                let pl = if opts.post_optimize {
                    Some(post_optimize_with_clearance(
                        grid,
                        piece_pts,
                        opts.los,
                        opts.clearance_m,
                    ))
                } else {
                    Polyline::new(grid, piece_pts.to_vec())
                };
                pl.filter(|p| path_is_clear(grid, &p.points))
            };
            match memo {
                Some(m) => {
                    let (pl, hit) = m.piece(
                        &piece_pts,
                        opts.los,
                        opts.clearance_m,
                        opts.post_optimize,
                        || make(&piece_pts),
                    );
                    report.shared += u64::from(hit);
                    pl
                }
                None => make(&piece_pts),
            }
        });
        match candidate {
            Some(pl) => {
                srep.new_cost = Some(pl.cost);
                if old_clear && pl.cost >= old_seg_cost {
                    report.discarded += 1;
                } else {
                    srep.replaced = true;
                    report.repaired += 1;
                    pieces.push((st.first, st.last + 1, pl));
                }
            }
            None => {
                if !old_clear {
                    need_fallback = true;
                }
            }
        }
        report.stretches.push(srep);
        if need_fallback {
            break;
        }
    }

    if !need_fallback
        && let Some(pl) = splice(grid, &path.points, &prep, pts, &origin, &pieces, goal)
    {
        report.new_cost = Some(pl.cost);
        report.outcome = if pieces.is_empty() {
            Outcome::Unchanged
        } else {
            Outcome::Repaired
        };
        return Ok(Repaired {
            path: Some(pl),
            report,
        });
    }
    // No local repair: full riskA* from the position.
    let r = full_replan(
        &mut ws.searcher,
        grid,
        pos,
        pos_cell,
        goal,
        opts,
        &remaining(budget, &report),
    )?;
    let r = match r {
        FullResult::Path(pl, e) if !path_is_clear(grid, &pl.points) => FullResult::NoPath(e),
        other => other,
    };
    finish_full(r, &mut report, Outcome::Fallback)
}

/// No original vertex: a densified point, or a point of a piece.
const NOT_A_VERTEX: u32 = u32::MAX;

/// Reconstruct and simplify (lines 31-32): the held path's points outside the pieces,
/// `pieces[k] = (a, b, pl)` in place of densified points `a..=b`, collinear points dropped.
/// `None` when the result misses the goal, leaves the map or touches a no-fly cell.
///
/// Beside the pieces only the held path's own vertices are taken: the densified points
/// between them are collinear, so [`simplify_collinear_indices`] would drop them anyway, and
/// the result is the same without the scan of a point per cell. A segment of the result that
/// is, bit for bit, a segment of the held path takes its cost and safety from `prep`, which
/// walked it on this grid; the others are walked. The cost is summed in order, as
/// [`Polyline::new`] does, from the same terms.
#[allow(clippy::too_many_arguments)]
fn splice(
    grid: &RiskGrid,
    held: &[Point],
    prep: &Prepared,
    dense: &[Point],
    origin: &[u32],
    pieces: &[(usize, usize, Polyline)],
    goal: Cell,
) -> Option<Polyline> {
    let last = dense.len() - 1;
    // The held path's vertex that densified point `j` is, if any.
    let vertex = |j: usize| -> u32 {
        if j == 0 {
            0
        } else if j == last {
            (held.len() - 1) as u32
        } else if origin[j] != origin[j - 1] {
            origin[j]
        } else {
            NOT_A_VERTEX
        }
    };
    let mut out: Vec<Point> = Vec::with_capacity(held.len() + 16);
    let mut tag: Vec<u32> = Vec::with_capacity(held.len() + 16);
    let keep = |out: &mut Vec<Point>, tag: &mut Vec<u32>, from: usize, to: usize| {
        for (j, &p) in dense.iter().enumerate().take(to).skip(from) {
            let v = vertex(j);
            if v != NOT_A_VERTEX {
                out.push(p);
                tag.push(v);
            }
        }
    };
    let mut next = 0usize;
    for (a, b, pl) in pieces {
        // Widened stretches may be adjacent (one's last point is the next one's first):
        // then no old point lies between their pieces, and the shared point, which ends
        // one piece and starts the next, is dropped by the dedup below.
        if next <= *a {
            keep(&mut out, &mut tag, next, *a);
        }
        let n = pl.points.len();
        for (i, &p) in pl.points.iter().enumerate() {
            // The piece's ends are densified points `a` and `b`.
            let v = match i {
                0 => vertex(*a),
                _ if i == n - 1 => vertex(*b),
                _ => NOT_A_VERTEX,
            };
            out.push(p);
            tag.push(v);
        }
        next = b + 1;
    }
    keep(&mut out, &mut tag, next, dense.len());
    // Zero-length pieces out (as `Vec::dedup_by` on the points would), then collinear points.
    let mut idx: Vec<usize> = (0..out.len()).collect();
    idx.dedup_by(|a, b| out[*a].dist2(out[*b]) < 1e-24);
    let pts: Vec<Point> = idx.iter().map(|&i| out[i]).collect();
    let kept: Vec<usize> = simplify_collinear_indices(&pts)
        .into_iter()
        .map(|i| idx[i])
        .collect();
    let points: Vec<Point> = kept.iter().map(|&i| out[i]).collect();
    if points.last().and_then(|&p| grid.cell_at(p)) != Some(goal) {
        return None;
    }
    if let [p] = points[..] {
        return grid
            .cell_at(p)
            .filter(|&c| !grid.is_no_fly(c))
            .map(|_| Polyline {
                points,
                cost: 0.0,
                length_m: 0.0,
            });
    }
    let (mut cost, mut length_m) = (0.0, 0.0);
    for w in kept.windows(2) {
        let (i, j) = (w[0], w[1]);
        let (p, q) = (out[i], out[j]);
        let k = tag[i] as usize;
        let held_segment =
            tag[i] != NOT_A_VERTEX && tag[j] as usize == k + 1 && p == held[k] && q == held[k + 1];
        let (c, clear) = if held_segment {
            (prep.seg_cost[k], prep.seg_clear[k])
        } else {
            (
                los::exact_cost(grid, p, q)?,
                los::segment_is_clear(grid, p, q),
            )
        };
        if !clear {
            return None;
        }
        cost += c;
        length_m += p.dist(q);
    }
    Some(Polyline {
        points,
        cost,
        length_m,
    })
}

/// The budget left after the expansions already reported.
fn remaining<'a>(b: &Budget<'a>, report: &RepairReport) -> Budget<'a> {
    Budget {
        max_expansions: b.max_expansions.saturating_sub(report.expanded).max(1),
        check_every: b.check_every,
        should_stop: b.should_stop,
    }
}

/// Marks the 8-connected M_diff component(s) containing `seeds` with the stretch's id. With
/// the change's memo, the components come labelled from it ([`RepairMemo::diff_areas`]):
/// the same cells, counted as visited as the fill would count them.
fn flood_fill(
    ws: &mut BorderlandWorkspace,
    memo: Option<&RepairMemo>,
    grid: &RiskGrid,
    diff: &DiffMap,
    seeds: &[u32],
    st: &mut Stretch,
    report: &mut RepairReport,
) {
    let before = st.cells.len();
    let shared = memo.and_then(|m| m.diff_areas(grid, diff));
    let comps: Option<Vec<&[u32]>> = shared
        .as_deref()
        .and_then(|a| seeds.iter().map(|&s| a.component(s)).collect());
    // A component holds at most every raised cell; a large change's component grows past
    // the hint as before.
    let hint = diff.increased_count().min(1 << 12);
    if comps.is_none() {
        st.cells.reserve(hint);
    }
    let (area, id, cells) = (&mut ws.area, st.id, &mut st.cells);
    let mut claim = |c: u32| {
        let new = area[c as usize] != id;
        if new {
            area[c as usize] = id;
            cells.push(c);
        }
        new
    };
    if let Some(comps) = comps {
        // Areas are only ever marked whole, so the claims of a seed's component are all new
        // or all old: its first cell tells which (many seeds share one component).
        for comp in comps {
            if comp.first().is_some_and(|&c| claim(c)) {
                for &c in &comp[1..] {
                    claim(c);
                }
            }
        }
    } else {
        let mut stack: Vec<u32> = Vec::with_capacity(hint);
        for &s in seeds {
            if claim(s) {
                stack.push(s);
            }
        }
        diff.grow_raised(grid.width(), grid.height(), &mut stack, claim);
    }
    report.cells_visited += (st.cells.len() - before) as u64;
}

/// Tries the branches of Alg. 3 for one stretch. Returns the branch and the cell chain from
/// `c_in` to `c_out`, or `None` when no local repair exists.
/// Alg. 3's candidate for the stretch, then (beyond the paper, [`BorderlandOptions::refine`])
/// a riskA* in a window round the area and the stretch, with a margin proportional to their
/// size, through the area at its new costs: it competes with the border-land candidate and
/// the cheaper chain wins.
#[allow(clippy::too_many_arguments)]
fn find_candidate(
    ws: &mut BorderlandWorkspace,
    memo: Option<&RepairMemo>,
    grid: &RiskGrid,
    st: &Stretch,
    old_pts: &[Point],
    c_in: Cell,
    c_out: Cell,
    has_no_fly: bool,
    opts: &RepairOptions,
    budget: &Budget<'_>,
    report: &mut RepairReport,
) -> Result<Option<(Branch, Vec<Cell>)>, RepairError> {
    let bl = opts.borderland;
    if !bl.refine {
        return find_paper_candidate(
            ws, memo, grid, st, old_pts, c_in, c_out, has_no_fly, false, opts, budget, report,
        );
    }
    // The border-land candidate (escape / circumnavigate) first: cheap, O(perimeter).
    let paper = find_paper_candidate(
        ws, memo, grid, st, old_pts, c_in, c_out, has_no_fly, true, opts, budget, report,
    )?;
    let w = grid.width() as usize;
    let (mut x0, mut y0, mut x1, mut y1) = (
        c_in.x.min(c_out.x),
        c_in.y.min(c_out.y),
        c_in.x.max(c_out.x),
        c_in.y.max(c_out.y),
    );
    for &c in &st.cells {
        let (x, y) = ((c as usize % w) as u32, (c as usize / w) as u32);
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    let extent = (x1 - x0).max(y1 - y0) + 1;
    let margin = bl
        .window_margin
        .max((extent as f64 * bl.refine_margin) as u32);
    let win = Window {
        x0: x0.saturating_sub(margin),
        y0: y0.saturating_sub(margin),
        x1: (x1 + margin).min(grid.width() - 1),
        y1: (y1 + margin).min(grid.height() - 1),
    };
    let local = window_search(
        &mut ws.searcher,
        memo,
        grid,
        c_in,
        c_out,
        opts,
        &win,
        budget,
        report,
    )?;
    let chain_cost = |cells: &[Cell]| crate::path::grid_path_metrics(grid, cells).0;
    match (local, paper) {
        (Some(local), Some((b, cells))) => {
            if chain_cost(&local) < chain_cost(&cells) - 1e-9 {
                Ok(Some((Branch::LocalWindow { margin }, local)))
            } else {
                Ok(Some((b, cells)))
            }
        }
        (Some(local), None) => Ok(Some((Branch::LocalWindow { margin }, local))),
        (None, Some(p)) => Ok(Some(p)),
        // Neither: the rest of Alg. 3 (reduce the area, or the growing no-fly window).
        (None, None) => find_paper_candidate(
            ws, memo, grid, st, old_pts, c_in, c_out, has_no_fly, false, opts, budget, report,
        ),
    }
}

/// Alg. 3 lines 9-19 for one stretch; with `ring_only`, stops after escape / circumnavigate.
#[allow(clippy::too_many_arguments)]
fn find_paper_candidate(
    ws: &mut BorderlandWorkspace,
    memo: Option<&RepairMemo>,
    grid: &RiskGrid,
    st: &Stretch,
    old_pts: &[Point],
    c_in: Cell,
    c_out: Cell,
    has_no_fly: bool,
    ring_only: bool,
    opts: &RepairOptions,
    budget: &Budget<'_>,
    report: &mut RepairReport,
) -> Result<Option<(Branch, Vec<Cell>)>, RepairError> {
    let w = grid.width() as usize;
    let idx = |c: Cell| c.y as usize * w + c.x as usize;
    let id = st.id;
    let in_area_full = |ws: &BorderlandWorkspace, i: usize| ws.area[i] == id;
    // The old stretch's own cells (touched by its segments).
    let mut stretch_cells: Vec<u32> = Vec::with_capacity(4 * old_pts.len());
    for s in old_pts.windows(2) {
        los::for_each_touched_cell(grid, s[0], s[1], |c| {
            // Consecutive segments share their end cells: repeats are dropped before the sort.
            let i = idx(c) as u32;
            if stretch_cells.last() != Some(&i) {
                stretch_cells.push(i);
            }
            true
        });
    }
    stretch_cells.sort_unstable();
    stretch_cells.dedup();
    // Escapes (lines 9-11): from the position, and symmetrically from the goal.
    let escape = in_area_full(ws, idx(c_in));
    let mut extra: Vec<u32> = vec![idx(c_in) as u32, idx(c_out) as u32];
    if escape {
        extra.extend(escape_chain(ws, grid, c_in, id, report));
    }
    if in_area_full(ws, idx(c_out)) {
        extra.extend(escape_chain(ws, grid, c_out, id, report));
    }
    let bl = opts.borderland;

    // Circumnavigate (line 13), or leave through x_esc.
    let area_cells: Vec<u32> = st.cells.clone();
    let r = search_border_land(
        ws,
        memo,
        grid,
        &area_cells,
        |ws: &BorderlandWorkspace, i| ws.area[i] == id,
        &stretch_cells,
        &extra,
        c_in,
        c_out,
        bl.ring_width,
        opts,
        budget,
        report,
    )?;
    if let Some(cells) = r {
        let b = if escape {
            Branch::Escape
        } else {
            Branch::Circumnavigate
        };
        return Ok(Some((b, cells)));
    }
    if ring_only {
        return Ok(None);
    }
    // Reduce the area (lines 15-16).
    if !has_no_fly {
        let mut risks: Vec<f32> = area_cells
            .iter()
            .map(|&c| grid.values()[c as usize])
            .collect();
        risks.sort_unstable_by(f32::total_cmp);
        risks.dedup();
        // Thresholds: up to `steps - 1` of the area's distinct risk values, evenly spaced from
        // the lowest, then +inf (the area is empty: the old stretch is allowed again).
        let steps = bl.reduce_steps.max(1) as usize;
        let below_top = risks.len().saturating_sub(1);
        let mut thresholds: Vec<f32> = if below_top == 0 {
            Vec::new()
        } else if below_top < steps {
            risks[..below_top].to_vec()
        } else {
            (0..steps - 1)
                .map(|s| risks[s * below_top / (steps - 1).max(1)])
                .collect()
        };
        thresholds.dedup();
        thresholds.push(f32::INFINITY);
        for (s, &t) in thresholds.iter().enumerate() {
            let s = s as u32 + 1;
            let kept: Vec<u32> = area_cells
                .iter()
                .copied()
                .filter(|&c| grid.values()[c as usize] > t)
                .collect();
            let vals = grid.values();
            let r = search_border_land(
                ws,
                memo,
                grid,
                &kept,
                |ws: &BorderlandWorkspace, i| ws.area[i] == id && vals[i] > t,
                &stretch_cells,
                &extra,
                c_in,
                c_out,
                bl.ring_width,
                opts,
                budget,
                report,
            )?;
            if let Some(cells) = r {
                return Ok(Some((Branch::Reduce { steps: s }, cells)));
            }
        }
    }
    // No-fly (lines 17-18): riskA* in M inside a window that doubles.
    let (mut x0, mut y0, mut x1, mut y1) = (
        c_in.x.min(c_out.x),
        c_in.y.min(c_out.y),
        c_in.x.max(c_out.x),
        c_in.y.max(c_out.y),
    );
    for &c in area_cells.iter().chain(&stretch_cells) {
        let (x, y) = ((c as usize % w) as u32, (c as usize / w) as u32);
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    let mut margin = bl.window_margin.max(1);
    loop {
        let win = Window {
            x0: x0.saturating_sub(margin),
            y0: y0.saturating_sub(margin),
            x1: (x1 + margin).min(grid.width() - 1),
            y1: (y1 + margin).min(grid.height() - 1),
        };
        let whole =
            win.x0 == 0 && win.y0 == 0 && win.x1 == grid.width() - 1 && win.y1 == grid.height() - 1;
        let res = window_search(
            &mut ws.searcher,
            memo,
            grid,
            c_in,
            c_out,
            opts,
            &win,
            budget,
            report,
        )?;
        match res {
            Some(cells) => {
                let b = if whole {
                    Branch::WholeMap
                } else {
                    Branch::NoFlyWindow { margin }
                };
                return Ok(Some((b, cells)));
            }
            None if whole => return Ok(None),
            None => margin = margin.saturating_mul(2),
        }
    }
}

/// Takes a search result: the cells, `None` for "no path", or the budget error.
fn take(
    res: Result<GridPath, PlanError>,
    report: &mut RepairReport,
) -> Result<Option<Vec<Cell>>, RepairError> {
    match res {
        Ok(p) => {
            report.expanded += p.expanded;
            Ok(Some(p.cells))
        }
        Err(PlanError::NoPath { expanded, .. }) => {
            report.expanded += expanded;
            Ok(None)
        }
        Err(PlanError::StartInNoFly(_)) | Err(PlanError::GoalInNoFly(_)) => Ok(None),
        Err(e) => Err(map_plan_error(e)),
    }
}

/// Breadth-first search from `from` (inside the area `id`) to the nearest flyable cell
/// outside it, with the move rules of the search; returns the chain's cells.
fn escape_chain(
    ws: &BorderlandWorkspace,
    grid: &RiskGrid,
    from: Cell,
    id: u32,
    report: &mut RepairReport,
) -> Vec<u32> {
    let w = grid.width() as i64;
    let start = (from.y as i64 * w + from.x as i64) as u32;
    let mut parent: HashMap<u32, u32> = HashMap::new();
    parent.insert(start, u32::MAX);
    let mut queue = std::collections::VecDeque::from([start]);
    while let Some(c) = queue.pop_front() {
        report.cells_visited += 1;
        if ws.area[c as usize] != id {
            let mut chain = vec![c];
            let mut k = c;
            while let Some(&p) = parent.get(&k) {
                if p == u32::MAX {
                    break;
                }
                chain.push(p);
                k = p;
            }
            return chain;
        }
        let (x, y) = (c as i64 % w, c as i64 / w);
        for (dx, dy) in N8 {
            let (nx, ny) = (x + dx, y + dy);
            if !grid.is_flyable_xy(nx, ny) {
                continue;
            }
            if dx != 0 && dy != 0 && !(grid.is_flyable_xy(nx, y) && grid.is_flyable_xy(x, ny)) {
                continue;
            }
            let ni = (ny * w + nx) as u32;
            if let std::collections::hash_map::Entry::Vacant(e) = parent.entry(ni) {
                e.insert(c);
                queue.push_back(ni);
            }
        }
    }
    Vec::new()
}

/// riskA* from `c_in` to `c_out` inside the border land of the area (`area` cells, with
/// membership `in_area`, true exactly for the cells of `area`): `rings` rings of flyable
/// cells outside it, the old stretch's cells outside it, and the `extra` cells.
#[allow(clippy::too_many_arguments)]
fn search_border_land(
    ws: &mut BorderlandWorkspace,
    memo: Option<&RepairMemo>,
    grid: &RiskGrid,
    area: &[u32],
    in_area: impl Fn(&BorderlandWorkspace, usize) -> bool,
    stretch_cells: &[u32],
    extra: &[u32],
    c_in: Cell,
    c_out: Cell,
    rings: u32,
    opts: &RepairOptions,
    budget: &Budget<'_>,
    report: &mut RepairReport,
) -> Result<Option<Vec<Cell>>, RepairError> {
    // The border land is a function of the grid and of these four inputs, so they are the
    // memo's key: a shared answer needs no rings built.
    let key = memo.map(|_| {
        let sorted = |v: Vec<u32>| {
            let mut v = v;
            v.sort_unstable();
            v.dedup();
            v
        };
        RegionKey::BorderLand {
            area: sorted(area.to_vec()),
            rings: rings.max(1),
            stretch: sorted(
                stretch_cells
                    .iter()
                    .copied()
                    .filter(|&c| !in_area(ws, c as usize))
                    .collect(),
            ),
            extra: sorted(extra.to_vec()),
        }
    });
    let b = remaining(budget, report);
    if let Some(answer) = memo_answer(memo, key.as_ref(), c_in, c_out, opts, &b, report) {
        return Ok(answer);
    }
    let gen_ = ws.new_region();
    let w = grid.width() as i64;
    let h = grid.height() as i64;
    let vals = grid.values();
    let mut layer: Vec<u32> = area.to_vec();
    for _ in 0..rings.max(1) {
        let mut next: Vec<u32> = Vec::new();
        for &c in &layer {
            let (x, y) = (c as i64 % w, c as i64 / w);
            for (dx, dy) in N8 {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w || ny >= h {
                    continue;
                }
                let ni = (ny * w + nx) as usize;
                if ws.region[ni] == gen_ || vals[ni] >= 1.0 || in_area(ws, ni) {
                    continue;
                }
                ws.region[ni] = gen_;
                next.push(ni as u32);
            }
        }
        report.cells_visited += next.len() as u64;
        layer = next;
    }
    for &c in stretch_cells {
        if !in_area(ws, c as usize) {
            ws.region[c as usize] = gen_;
        }
    }
    for &c in extra {
        ws.region[c as usize] = gen_;
    }
    let BorderlandWorkspace {
        searcher, region, ..
    } = ws;
    let region_ref: &Vec<u32> = region;
    let wu = grid.width() as usize;
    let reg = FnRegion(move |x: u32, y: u32| region_ref[y as usize * wu + x as usize] == gen_);
    run_search(
        searcher, memo, key, grid, c_in, c_out, opts, &reg, &b, report,
    )
}

fn window_key(w: &Window) -> RegionKey {
    RegionKey::Window([w.x0, w.y0, w.x1, w.y1])
}

/// A local search from `c_in` to `c_out` in a window, answered from the memo when an
/// earlier repair of this map change ran it ([`memo_answer`], [`run_search`]).
#[allow(clippy::too_many_arguments)]
fn window_search(
    searcher: &mut Searcher,
    memo: Option<&RepairMemo>,
    grid: &RiskGrid,
    c_in: Cell,
    c_out: Cell,
    opts: &RepairOptions,
    win: &Window,
    budget: &Budget<'_>,
    report: &mut RepairReport,
) -> Result<Option<Vec<Cell>>, RepairError> {
    let key = memo.map(|_| window_key(win));
    let b = remaining(budget, report);
    if let Some(answer) = memo_answer(memo, key.as_ref(), c_in, c_out, opts, &b, report) {
        return Ok(answer);
    }
    run_search(
        searcher, memo, key, grid, c_in, c_out, opts, win, &b, report,
    )
}

/// The memo's answer to the search over the region `key` stands for, if it has one within
/// the budget `b`. The report counts the expansions it took when it ran (the work behind the
/// answer) and one more shared answer.
fn memo_answer(
    memo: Option<&RepairMemo>,
    key: Option<&RegionKey>,
    c_in: Cell,
    c_out: Cell,
    opts: &RepairOptions,
    b: &Budget<'_>,
    report: &mut RepairReport,
) -> Option<Option<Vec<Cell>>> {
    let a = memo?.search(c_in, c_out, &opts.plan, key?, b.max_expansions)?;
    report.expanded += a.expanded;
    report.shared += 1;
    Some(a.cells)
}

/// Runs the search over `region` within budget `b` and, when it ran to its end, stores its
/// answer under `key` for the other repairs of this map change.
#[allow(clippy::too_many_arguments)]
fn run_search<R: Region>(
    searcher: &mut Searcher,
    memo: Option<&RepairMemo>,
    key: Option<RegionKey>,
    grid: &RiskGrid,
    c_in: Cell,
    c_out: Cell,
    opts: &RepairOptions,
    region: &R,
    b: &Budget<'_>,
    report: &mut RepairReport,
) -> Result<Option<Vec<Cell>>, RepairError> {
    let res = searcher.search(grid, c_in, c_out, &opts.plan, region, b);
    if let (Some(m), Some(k)) = (memo, key) {
        let answer = match &res {
            Ok(p) => Some(SearchAnswer {
                cells: Some(p.cells.clone()),
                expanded: p.expanded,
            }),
            Err(PlanError::NoPath { expanded, .. }) => Some(SearchAnswer {
                cells: None,
                expanded: *expanded,
            }),
            _ => None,
        };
        if let Some(a) = answer {
            m.store_search(c_in, c_out, &opts.plan, k, a);
        }
    }
    take(res, report)
}

/// The larger side, in cells, of the bounding box of `cells`.
fn area_extent(grid: &RiskGrid, cells: &[u32]) -> u32 {
    let w = grid.width() as usize;
    let mut b = (u32::MAX, u32::MAX, 0u32, 0u32);
    for &c in cells {
        let (x, y) = ((c as usize % w) as u32, (c as usize / w) as u32);
        b = (b.0.min(x), b.1.min(y), b.2.max(x), b.3.max(y));
    }
    if cells.is_empty() {
        0
    } else {
        (b.2 - b.0).max(b.3 - b.1) + 1
    }
}

/// Inserts collinear points so that consecutive points are at most `step` apart.
fn densify(points: &[Point], step: f64) -> (Vec<Point>, Vec<u32>) {
    let parts = |w: &[Point]| (w[0].dist(w[1]) / step).ceil() as usize;
    // Sized once: a post-optimized path of a few vertices becomes hundreds of points, and
    // growing the two vectors step by step was a visible part of a repair's allocations.
    let total = points.windows(2).map(|w| parts(w).max(1)).sum::<usize>() + 1;
    let mut out = Vec::with_capacity(total);
    // The input segment each output segment lies on.
    let mut origin = Vec::with_capacity(total);
    for (k, w) in points.windows(2).enumerate() {
        out.push(w[0]);
        origin.push(k as u32);
        let n = parts(w);
        for i in 1..n {
            out.push(w[0].lerp(w[1], i as f64 / n as f64));
            origin.push(k as u32);
        }
    }
    if let Some(&l) = points.last() {
        out.push(l);
    }
    origin.truncate(out.len().saturating_sub(1));
    (out, origin)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    /// Every densified segment lies on the input segment `densify` names for it, and the
    /// segments follow the input in order.
    #[test]
    fn densified_segments_name_the_input_segment_they_lie_on() {
        let mut rng = SplitMix64::new(11);
        for _ in 0..200 {
            let n = 1 + rng.below(6) as usize;
            let mut pts: Vec<Point> = (0..n)
                .map(|_| Point::new(rng.range_f64(0.0, 80.0), rng.range_f64(0.0, 60.0)))
                .collect();
            if n > 2 && rng.below(4) == 0 {
                pts[1] = pts[0]; // a repeated point
            }
            let (dense, origin) = densify(&pts, 5.0);
            assert_eq!(origin.len(), dense.len().saturating_sub(1));
            assert!(origin.windows(2).all(|w| w[0] <= w[1]));
            for (i, &k) in origin.iter().enumerate() {
                let (a, b) = (pts[k as usize], pts[k as usize + 1]);
                for p in [dense[i], dense[i + 1]] {
                    // On the segment: the distances add up.
                    let gap = a.dist(p) + p.dist(b) - a.dist(b);
                    assert!(gap.abs() < 1e-9, "{p:?} off {a:?} -> {b:?}");
                }
            }
        }
    }

    /// `splice` gives what the plain reconstruction gives: every densified point kept, the
    /// pieces in, `simplify_collinear`, then the whole path checked and measured. Points,
    /// cost and length are compared bit for bit, on random held paths (some with straight
    /// runs and repeated points), pieces and no-fly cells.
    #[test]
    fn the_splice_equals_the_plain_reconstruction() {
        use crate::postopt::simplify_collinear;
        let mut rng = SplitMix64::new(29);
        let (mut refused, mut spliced, mut reused) = (0, 0, 0);
        for _ in 0..3000 {
            let mut grid = RiskGrid::uniform(40, 30, 5.0, 0.2).unwrap();
            for _ in 0..rng.below(4) {
                let c = Cell::new(rng.below(40) as u32, rng.below(30) as u32);
                grid.set(c, 1.0).unwrap();
            }
            let rnd = |rng: &mut SplitMix64| {
                Point::new(rng.range_f64(1.0, 199.0), rng.range_f64(1.0, 149.0))
            };
            let n = 2 + rng.below(6) as usize;
            let mut held: Vec<Point> = (0..n).map(|_| rnd(&mut rng)).collect();
            if rng.below(3) == 0 {
                // A vertex in the middle of a straight run, and a repeated point.
                let k = rng.below(n as u64 - 1) as usize;
                held.insert(k + 1, held[k].lerp(held[k + 1], 0.5));
                let r = rng.below(held.len() as u64) as usize;
                held.insert(r, held[r]);
            }
            let Some(goal) = grid.cell_at(*held.last().unwrap()) else {
                continue;
            };
            if grid.is_no_fly(grid.cell_at(held[0]).unwrap()) || grid.is_no_fly(goal) {
                continue;
            }
            let path = CurrentPath::new(held.clone());
            let prep = prepare_segments(&grid, &path, goal).unwrap();
            let (dense, origin) = densify(&held, grid.cell_size_m());
            // Up to two pieces on disjoint (maybe adjacent) ranges of densified points.
            let mut pieces: Vec<(usize, usize, Polyline)> = Vec::new();
            let mut from = 0usize;
            for _ in 0..1 + rng.below(2) {
                if from + 1 >= dense.len() {
                    break;
                }
                let a = from + rng.below((dense.len() - 1 - from) as u64) as usize;
                let b = a + 1 + rng.below((dense.len() - 1 - a) as u64).min(6) as usize;
                let mut pts = vec![dense[a]];
                for _ in 0..rng.below(3) {
                    pts.push(rnd(&mut rng));
                }
                if rng.below(3) == 0 {
                    pts.push(dense[a].lerp(dense[b], 0.5)); // straight on
                }
                pts.push(dense[b]);
                pieces.push((a, b, Polyline::new(&grid, pts).unwrap()));
                from = b;
            }
            // The plain reconstruction.
            let mut out: Vec<Point> = Vec::new();
            let mut next = 0usize;
            for (a, b, pl) in &pieces {
                if next <= *a {
                    out.extend_from_slice(&dense[next..*a]);
                }
                out.extend_from_slice(&pl.points);
                next = b + 1;
            }
            out.extend_from_slice(&dense[next..]);
            out.dedup_by(|a, b| a.dist(*b) < 1e-12);
            let out = simplify_collinear(&out);
            let want = (out.last().and_then(|&p| grid.cell_at(p)) == Some(goal)
                && path_is_clear(&grid, &out))
            .then(|| Polyline::new(&grid, out))
            .flatten();
            let got = splice(&grid, &held, &prep, &dense, &origin, &pieces, goal);
            match (&got, &want) {
                (Some(g), Some(w)) => {
                    assert_eq!(g.points, w.points);
                    assert_eq!(g.cost.to_bits(), w.cost.to_bits());
                    assert_eq!(g.length_m.to_bits(), w.length_m.to_bits());
                    spliced += 1;
                    reused += g
                        .points
                        .windows(2)
                        .filter(|s| held.windows(2).any(|h| h == *s))
                        .count();
                }
                (None, None) => refused += 1,
                _ => panic!("splice {got:?}, plain {want:?}, held {held:?}, pieces {pieces:?}"),
            }
        }
        assert!(
            spliced > 500 && refused > 200 && reused > 500,
            "{spliced} spliced, {refused} refused, {reused} held segments kept"
        );
    }

    /// A run of segments that touches a later stretch's area first and an earlier one's
    /// after is merged from the earlier one: every area belongs to one stretch. The path
    /// crosses wall A alone, then wall B alone, then B and A in one run (B's column is one
    /// cell east of A's, so a crossing of both touches them without a gap).
    #[test]
    fn a_run_touching_two_stretches_merges_from_the_earliest() {
        let (w, h) = (24u32, 24u32);
        let g0 = RiskGrid::uniform(w, h, 1.0, 0.2).unwrap();
        let mut g1 = g0.clone();
        // Rows counted from the top; world y = h - row - 0.5 at a cell's centre.
        let (a_rows, b_rows) = (2..=20, 10..=20);
        for r in a_rows.clone() {
            g1.set(Cell::new(10, r), 0.7).unwrap();
        }
        for r in b_rows.clone() {
            g1.set(Cell::new(12, r), 0.7).unwrap();
        }
        let raised = a_rows.count() + b_rows.count();
        let y = |row: u32| h as f64 - row as f64 - 0.5;
        let points = vec![
            Point::new(8.5, y(5)),   // west of A, at a row without B
            Point::new(14.5, y(5)),  // across A only
            Point::new(14.5, y(14)), // north, east of B
            Point::new(11.5, y(14)), // across B only, into the gap column
            Point::new(11.5, y(22)), // north along the gap, past both walls
            Point::new(14.5, y(22)),
            Point::new(14.5, y(16)),
            Point::new(6.5, y(16)), // across B, then A
        ];
        let goal = g1.cell_at(*points.last().unwrap()).unwrap();
        let diff = DiffMap::between(&g0, &g1).unwrap();
        let path = CurrentPath::new(points);
        let mut ws = BorderlandWorkspace::new();
        let r = repair(
            &mut ws,
            &g1,
            &diff,
            &path,
            goal,
            &RepairOptions::default(),
            &Budget::unlimited(),
        )
        .unwrap();
        let areas: usize = r.report.stretches.iter().map(|s| s.area_cells).sum();
        assert!(
            areas <= raised,
            "{areas} area cells over the stretches, {raised} raised: {:?}",
            r.report.stretches
        );
        // The first crossing of A is a stretch of its own until the last run joins it.
        assert_eq!(r.report.stretches.len(), 1, "{:?}", r.report.stretches);
        assert_eq!(r.report.stretches[0].area_cells, raised);
    }

    /// The box test never skips a segment that touches a cell of the box.
    #[test]
    fn the_box_prefilter_never_skips_a_segment_that_touches_the_box() {
        let grid = RiskGrid::uniform(40, 30, 5.0, 0.2).unwrap();
        let mut rng = SplitMix64::new(3);
        let (mut inside, mut skipped) = (0, 0);
        for _ in 0..50_000 {
            let p = Point::new(rng.range_f64(0.0, 200.0), rng.range_f64(0.0, 150.0));
            // A box of up to 4 x 4 cells near the segment's start.
            let pc = grid.cell_at(p).unwrap();
            let mut near = |c: u32, n: u32| {
                (c as i64 + rng.below(11) as i64 - 5).clamp(0, n as i64 - 1) as u32
            };
            let (x0, y0) = (near(pc.x, 40), near(pc.y, 30));
            let bb = (
                x0,
                y0,
                (x0 + rng.below(4) as u32).min(39),
                (y0 + rng.below(4) as u32).min(29),
            );
            // Short segments as Borderland walks them, some ending on cell sides.
            let mut q = Point::new(
                p.x_m + rng.range_f64(-6.0, 6.0),
                p.y_m + rng.range_f64(-6.0, 6.0),
            );
            if rng.below(3) == 0 {
                q = Point::new((q.x_m / 5.0).round() * 5.0, (q.y_m / 5.0).round() * 5.0);
            }
            let mut touches = false;
            los::for_each_touched_cell(&grid, p, q, |c| {
                touches |= c.x >= bb.0 && c.x <= bb.2 && c.y >= bb.1 && c.y <= bb.3;
                true
            });
            let may = los::may_touch_box(&grid, p, q, bb);
            assert!(may || !touches, "{p:?} -> {q:?} touches {bb:?}");
            inside += touches as usize;
            skipped += !may as usize;
        }
        assert!(
            inside > 1000 && skipped > 1000,
            "{inside} touching, {skipped} skipped"
        );
    }
}
