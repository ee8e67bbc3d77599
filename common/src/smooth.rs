//! Dubins smoothing of a waypoint path (paper Sec. 5): a flyable curve of bounded curvature
//! through the waypoints of the (post-optimized) polyline, that never touches a no-fly cell.
//!
//! How it works (details and reasons in `docs/dubins.md`):
//! 1. **Headings.** The ends take the direction of their segment (or a heading the caller
//!    gives, e.g. the UAV's current one). Each interior waypoint gets a few candidate
//!    headings between its incoming and outgoing directions (the bisector first).
//! 2. **Joining.** Consecutive poses are joined by the shortest Dubins path. Among the
//!    candidates, a dynamic programme over the waypoints picks the headings that give the
//!    shortest total curve whose every leg is safe and within the deviation cap.
//!    Legs are checked lazily: only legs on the current best chain are checked, and a failed leg
//!    is struck out before the programme runs again.
//! 3. **Safety.** A leg is safe when it touches no no-fly cell and stays on the map, checked
//!    *exactly* over closed cells (arcs are cut at every grid line they cross), the same rule
//!    as line-of-sight segments in `los`.
//! 4. **Repair.** A leg over the deviation cap counts as failed, like an unsafe one. When no
//!    heading choice gives a good leg, that leg is repaired, in this order:
//!    - its radius is lowered step by step (x0.7) down to `min_turn_radius_m`;
//!    - a waypoint is inserted at its mid-point, if the leg can hold two turns. The point lies
//!      on the polyline and takes its heading, so it pulls the curve towards the polyline,
//!      which is known to be flyable;
//!    - with [`SmoothTuning::cut_corners`], the corner at its sharper end is cut;
//!    - unless the cap is strict, a leg that is safe but over the cap is accepted.
//!
//!    When nothing is left to try, the result is an error naming the leg and the cell. An
//!    unsafe curve is never returned.
//! 5. **After a repair** ([`smooth_spliced`]): the old curve is kept where the path did not
//!    change (every kept leg checked again on the new map), and only the changed stretch is
//!    smoothed, between the old curve's poses at its ends.

mod geom;

use std::collections::BinaryHeap;
use std::f64::consts::FRAC_PI_2;

use serde::{Deserialize, Serialize};

use crate::delta::DiffMap;
pub use crate::dubins::Pose;
use crate::dubins::{DubinsError, DubinsPath, wrap_pi};
use crate::grid::{Cell, Point, RiskGrid};
use crate::memo::RepairMemo;
use geom::Piece;

/// One leg of a trajectory: a Dubins path (word, lengths, radius, start pose).
pub type Segment = DubinsPath;

/// Options of the smoother. Only the two radii, so callers can write the struct literally;
/// the finer knobs are in [`SmoothTuning`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SmoothOptions {
    /// The turn radius the curve is built with (metres).
    pub turn_radius_m: f64,
    /// Smallest radius the repair may fall back to (metres): the vehicle's tightest turn.
    pub min_turn_radius_m: f64,
}

impl Default for SmoothOptions {
    /// 10 m radius, as in the paper's Fig. 7, with repair down to 2.5 m.
    fn default() -> Self {
        Self::new(10.0, 2.5)
    }
}

impl SmoothOptions {
    pub const fn new(turn_radius_m: f64, min_turn_radius_m: f64) -> Self {
        Self {
            turn_radius_m,
            min_turn_radius_m,
        }
    }

    /// Checks the options and names the first bad field.
    pub fn validate(&self) -> Result<(), SmoothError> {
        if !(self.turn_radius_m.is_finite() && self.turn_radius_m > 0.0) {
            return bad(
                "turn_radius_m",
                self.turn_radius_m,
                "must be a finite positive number of metres",
            );
        }
        if !(self.min_turn_radius_m.is_finite() && self.min_turn_radius_m > 0.0) {
            return bad(
                "min_turn_radius_m",
                self.min_turn_radius_m,
                "must be a finite positive number of metres",
            );
        }
        if self.min_turn_radius_m > self.turn_radius_m {
            return bad(
                "min_turn_radius_m",
                self.min_turn_radius_m,
                "must not exceed turn_radius_m",
            );
        }
        Ok(())
    }
}

fn bad(field: &'static str, value: f64, reason: &'static str) -> Result<(), SmoothError> {
    Err(SmoothError::BadOption {
        field,
        value,
        reason,
    })
}

/// Finer knobs of the smoother; `Default` is what [`smooth_path`] uses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SmoothTuning {
    /// Largest distance a leg may stray from its polyline segment (metres). This stops the
    /// wide loops Dubins legs make between waypoints closer than the turn radius: a leg
    /// over the cap is treated like an unsafe one (other headings, then a tighter radius).
    /// `None` means `turn_radius_m / 2` (measured in `docs/dubins.md`); give
    /// `Some(f64::MAX)` to turn the cap off.
    pub max_deviation_m: Option<f64>,
    /// Candidate headings per interior waypoint, spread evenly between the incoming and
    /// outgoing directions (1 = the bisector only, the naive choice).
    pub heading_candidates: u32,
    /// How many waypoints the repair may insert in total (mid-points and corner cuts).
    pub max_inserted_waypoints: u32,
    /// Let the repair cut a corner it cannot turn through (see [`Trajectory::cut_corners`]),
    /// as a last resort before an error. The curve then no longer passes through that
    /// waypoint and may be shorter than the polyline. Off by default: the curve passes
    /// through every waypoint or smoothing fails.
    pub cut_corners: bool,
    /// Fail rather than exceed the deviation cap. Off: a leg that is safe but over the cap at
    /// the smallest radius is accepted (and counted in [`Trajectory::over_cap_legs`]).
    pub strict_deviation_cap: bool,
    /// Heading at the first waypoint (e.g. the UAV's current heading when replanning in
    /// flight); default: the direction of the first segment.
    pub start_heading_rad: Option<f64>,
    /// Heading at the last waypoint; default: the direction of the last segment.
    pub goal_heading_rad: Option<f64>,
    /// Room, in metres, every leg must keep from no-fly cells and the map's edge, on both
    /// sides ([`Trajectory::keeps_room`]); a short leg at the curve's first or last point
    /// owes half of that point's room when it is below twice the clearance
    /// ([`end_clearance_m`]). 0 (the default) only forbids touching them, like the paper; a
    /// vehicle that tracks the curve with some error needs more, see
    /// [`flight_clearance_m`]. Must be below `min_turn_radius_m`; the check is exact for
    /// cells wider than the clearance.
    pub clearance_m: f64,
}

impl Default for SmoothTuning {
    fn default() -> Self {
        Self {
            max_deviation_m: None,
            heading_candidates: 5,
            max_inserted_waypoints: 256,
            cut_corners: false,
            strict_deviation_cap: false,
            start_heading_rad: None,
            goal_heading_rad: None,
            clearance_m: 0.0,
        }
    }
}

impl SmoothTuning {
    /// The deviation cap in force for `opts` (metres).
    pub fn deviation_cap_m(&self, opts: &SmoothOptions) -> f64 {
        self.max_deviation_m.unwrap_or(0.5 * opts.turn_radius_m)
    }

    /// Checks the knobs and names the first bad field.
    pub fn validate(&self, opts: &SmoothOptions) -> Result<(), SmoothError> {
        let cap = self.deviation_cap_m(opts);
        if cap.is_nan() || cap <= 0.0 {
            return bad(
                "max_deviation_m",
                cap,
                "must be a positive number of metres",
            );
        }
        if self.heading_candidates == 0 {
            return bad("heading_candidates", 0.0, "must be at least 1");
        }
        if !(self.clearance_m.is_finite()
            && self.clearance_m >= 0.0
            && self.clearance_m < opts.min_turn_radius_m)
        {
            return bad(
                "clearance_m",
                self.clearance_m,
                "must be a finite number of metres, at least 0 and below min_turn_radius_m",
            );
        }
        for (field, h) in [
            ("start_heading_rad", self.start_heading_rad),
            ("goal_heading_rad", self.goal_heading_rad),
        ] {
            if let Some(h) = h
                && !h.is_finite()
            {
                return bad(field, h, "must be a finite angle in radians");
            }
        }
        Ok(())
    }
}

/// Where a curve meets a no-fly cell or leaves the map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Conflict {
    /// The no-fly cell touched; `None` when the curve leaves the map.
    pub cell: Option<Cell>,
    /// A point of the curve at (or next to) the conflict.
    pub x_m: f64,
    pub y_m: f64,
}

impl std::fmt::Display for Conflict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.cell {
            Some(c) => write!(
                f,
                "touches no-fly cell {c} near ({:.3}, {:.3}) m",
                self.x_m, self.y_m
            ),
            None => write!(
                f,
                "leaves the map near ({:.3}, {:.3}) m",
                self.x_m, self.y_m
            ),
        }
    }
}

/// Why smoothing failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SmoothError {
    #[error("no waypoints to smooth")]
    Empty,
    #[error("waypoint {index} is not a finite point: ({x_m}, {y_m})")]
    NonFinite { index: usize, x_m: f64, y_m: f64 },
    #[error("smoothing option {field} = {value}: {reason}")]
    BadOption {
        field: &'static str,
        value: f64,
        reason: &'static str,
    },
    #[error("waypoint {index} at ({x_m:.3}, {y_m:.3}) m is outside the map")]
    WaypointOutside { index: usize, x_m: f64, y_m: f64 },
    #[error("waypoint {index} at ({x_m:.3}, {y_m:.3}) m touches no-fly cell {cell}")]
    WaypointNoFly {
        index: usize,
        x_m: f64,
        y_m: f64,
        cell: Cell,
    },
    #[error(
        "no safe curve between waypoints {leg} and {}: at radius {radius_m} m with {inserted} \
         inserted waypoints the curve still {conflict}",
        leg + 1
    )]
    Unsafe {
        /// Index of the polyline segment (waypoint `leg` to `leg + 1`).
        leg: usize,
        radius_m: f64,
        inserted: usize,
        conflict: Conflict,
    },
    #[error(
        "no curve between waypoints {leg} and {} within the deviation cap of {cap_m} m: at \
         radius {radius_m} m it strays {deviation_m:.3} m from the polyline",
        leg + 1
    )]
    DeviationCap {
        leg: usize,
        radius_m: f64,
        deviation_m: f64,
        cap_m: f64,
    },
    #[error("Dubins path: {0}")]
    Dubins(#[from] DubinsError),
}

/// A smoothed trajectory: Dubins legs joining consecutive waypoint poses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// One Dubins path per leg, in order; `segments[i].start == waypoints[i]`.
    pub segments: Vec<Segment>,
    /// The poses the curve passes through: the input waypoints (after dropping repeats) plus
    /// any the repair inserted, with the headings chosen there.
    pub waypoints: Vec<Pose>,
    /// Total curve length (metres).
    pub length_m: f64,
    /// Largest distance from the curve to the input polyline (metres), measured at
    /// `deviation_step_m` along the curve (so exact to within half that step).
    pub max_deviation_m: f64,
    pub deviation_step_m: f64,
    /// Exact risk integral along the curve (Eq. 6, metres x risk), like `Polyline::cost`.
    pub cost: f64,
    /// Mid-point waypoints the repair inserted.
    pub inserted_waypoints: usize,
    /// Corners the repair cut: the curve passes through two points on the vertex's
    /// segments instead of through the vertex itself.
    pub cut_corners: usize,
    /// Legs that were let exceed the deviation cap because nothing else was safe.
    pub over_cap_legs: usize,
    /// Smallest turn radius used by any leg (metres).
    pub min_radius_used_m: f64,
    /// What [`Trajectory::check_for_flight`] found of this curve, for the next check of a
    /// curve that keeps some of its legs. Local to the process that checked it: never sent
    /// (a received curve has none) and ignored by `==`. It speaks of these `segments`: code
    /// that changes a checked curve's legs must reset it (`FlightCheck::default()`), and a
    /// record must never be copied onto another curve.
    #[serde(skip)]
    pub flight_check: FlightCheck,
}

/// The record of a passed [`Trajectory::check_for_flight`]: every leg of the curve and its
/// parallels at `band` metres touch no no-fly cell of the grid with this
/// [`RiskGrid::stamp`]. Nothing (the default) when the curve was not checked, or passed
/// only by its samples. Equal to every other record, so that a checked curve equals the
/// same curve unchecked.
#[derive(Debug, Clone, Copy, Default)]
pub struct FlightCheck(Option<(u64, u64)>);

impl FlightCheck {
    /// Whether the record is of a check on these grid contents.
    pub fn is_for(&self, grid: &RiskGrid) -> bool {
        self.0.is_some_and(|(stamp, _)| stamp == grid.stamp())
    }
}

impl PartialEq for FlightCheck {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// The point of a trajectory closest to a query point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Projection {
    /// Arc length along the trajectory (metres).
    pub s_m: f64,
    /// Signed lateral offset: positive when the point is left of the direction of travel.
    /// Its magnitude is the distance, except beyond the ends of the curve.
    pub cross_track_m: f64,
    /// Distance from the point to the curve (metres).
    pub distance_m: f64,
    /// The curve's pose at `s_m`.
    pub pose: Pose,
}

/// The step, in metres, at which UAVs sample a published curve into the path they steer
/// along; the planner publishes a curve only when it is clear sampled at this step
/// ([`Trajectory::is_clear_as_flown`]).
pub const FLIGHT_SAMPLE_STEP_M: f64 = 0.5;

/// Room, in metres, a published curve keeps from no-fly cells for the vehicle's tracking
/// error: the simulated follower stayed within 0.48 m of the curve in 10 000 cases of the
/// flight property test (`docs/dubins.md`), so 1 m leaves it a margin of two.
pub const FLIGHT_CLEARANCE_M: f64 = 1.0;

/// The clearance used on `grid`: [`FLIGHT_CLEARANCE_M`], but at most a quarter of a cell, so
/// that every grid path (whose moves keep half a cell from cells they do not enter) and its
/// post-optimized shortcuts can still be smoothed on fine maps.
pub fn flight_clearance_m(grid: &RiskGrid) -> f64 {
    FLIGHT_CLEARANCE_M.min(0.25 * grid.cell_size_m())
}

/// The clearance owed by a short leg ([`end_leg_is_short`]) that starts or ends at `p`, a
/// curve's first or last point, when the curve must keep `clearance_m`: that clearance,
/// unless `p` itself lies closer than twice it to a no-fly cell or the map's edge (a goal
/// next to a building), where it is half of `p`'s room. A curve cannot keep from a wall more
/// room than its end point has, and asking it to made every mission to such a goal fly its
/// polyline; every other leg still owes the whole clearance, and every leg still touches no
/// no-fly cell.
pub fn end_clearance_m(grid: &RiskGrid, p: Point, clearance_m: f64) -> f64 {
    if clearance_m.is_nan() || clearance_m <= 0.0 {
        return clearance_m;
    }
    let room = room_at(grid, p, 2.0 * clearance_m);
    if room >= 2.0 * clearance_m {
        clearance_m
    } else {
        0.5 * room
    }
}

/// Distance from `p` to the nearest no-fly cell (its closed square) or the map's edge, when
/// below `limit`; otherwise some value of at least `limit`.
fn room_at(grid: &RiskGrid, p: Point, limit: f64) -> f64 {
    let edge = p
        .x_m
        .min(p.y_m)
        .min(grid.width_m() - p.x_m)
        .min(grid.height_m() - p.y_m)
        .max(0.0);
    let Some(c) = grid.cell_at(p) else {
        return 0.0;
    };
    let reach = (limit / grid.cell_size_m()).ceil().min(64.0) as i64 + 1;
    // A cell beyond the block scanned lies more than `reach` cells away.
    let mut room = edge.min(limit).min(reach as f64 * grid.cell_size_m());
    for y in (c.y as i64 - reach).max(0)..=(c.y as i64 + reach).min(grid.height() as i64 - 1) {
        for x in (c.x as i64 - reach).max(0)..=(c.x as i64 + reach).min(grid.width() as i64 - 1) {
            let cell = Cell::new(x as u32, y as u32);
            if grid.is_no_fly(cell) {
                room = room.min(grid.dist_to_cell(cell, p));
            }
        }
    }
    room
}

/// The clearances owed by a curve's first and last legs ([`end_clearance_m`]).
///
/// The allowance holds only for a short end leg: one whose chord is at most a cell or two
/// turn radii ([`end_leg_is_short`]). A longer end leg owes the whole clearance, so the room
/// is given up only near the end point, not along a long leg that arrives there; the
/// smoother's repair splits a long end leg that fails until its last part is short.
#[derive(Debug, Clone, Copy)]
struct EndRoom {
    start: f64,
    goal: f64,
}

impl EndRoom {
    fn new(grid: &RiskGrid, start: Option<Point>, goal: Option<Point>, clearance_m: f64) -> Self {
        let at =
            |p: Option<Point>| p.map_or(clearance_m, |p| end_clearance_m(grid, p, clearance_m));
        Self {
            start: at(start),
            goal: at(goal),
        }
    }

    /// The clearance owed by `leg`, leg `i` of `n`.
    fn for_leg(
        &self,
        grid: &RiskGrid,
        clearance_m: f64,
        leg: &DubinsPath,
        i: usize,
        n: usize,
    ) -> f64 {
        self.owed(grid, clearance_m, leg, i == 0, i + 1 == n)
    }

    /// The clearance owed by `leg` when it is the curve's first, or last, or neither.
    fn owed(
        &self,
        grid: &RiskGrid,
        clearance_m: f64,
        leg: &DubinsPath,
        first: bool,
        last: bool,
    ) -> f64 {
        if !(first && self.start < clearance_m || last && self.goal < clearance_m)
            || !end_leg_is_short(grid, leg)
        {
            return clearance_m;
        }
        let mut c = clearance_m;
        if first {
            c = c.min(self.start);
        }
        if last {
            c = c.min(self.goal);
        }
        c
    }
}

/// Whether an end leg may take [`end_clearance_m`]'s allowance: its chord is at most one
/// cell or two of its turn radii. Such a leg stays near its end point; a leg the smoother
/// cannot split further (a chord under two minimum radii) is always short.
pub fn end_leg_is_short(grid: &RiskGrid, leg: &DubinsPath) -> bool {
    let chord = leg.start.point().dist(leg.endpoint().point());
    chord <= grid.cell_size_m().max(2.0 * leg.radius_m)
}

impl Trajectory {
    fn single_point(p: Pose) -> Self {
        Self {
            segments: Vec::new(),
            waypoints: vec![p],
            length_m: 0.0,
            max_deviation_m: 0.0,
            deviation_step_m: 0.0,
            cost: 0.0,
            inserted_waypoints: 0,
            cut_corners: 0,
            over_cap_legs: 0,
            min_radius_used_m: 0.0,
            flight_check: FlightCheck::default(),
        }
    }

    pub fn length_m(&self) -> f64 {
        self.length_m
    }

    pub fn start_pose(&self) -> Pose {
        self.waypoints[0]
    }

    pub fn end_pose(&self) -> Pose {
        self.segments
            .last()
            .map_or(self.waypoints[0], DubinsPath::endpoint)
    }

    /// The pose after `s_m` metres along the curve (clamped to `[0, length]`).
    pub fn pose_at(&self, s_m: f64) -> Pose {
        let mut rest = if s_m.is_nan() { 0.0 } else { s_m.max(0.0) };
        for seg in &self.segments {
            let l = seg.length();
            if rest <= l {
                return seg.sample(rest);
            }
            rest -= l;
        }
        self.end_pose()
    }

    /// Poses every `step_m` metres from the start, with the end pose last. A step that is not
    /// positive (or would give more than ten million samples) is widened.
    pub fn sample(&self, step_m: f64) -> Vec<Pose> {
        let n = self
            .sample_step(step_m)
            .map_or(1, |step| (self.length_m / step) as usize + 2);
        let mut out = Vec::with_capacity(n);
        self.any_sample(
            step_m,
            |_| true,
            |_, p| {
                out.push(p);
                false
            },
        );
        out
    }

    /// Whether `hit(i, pose)` holds for a sample of [`sample`](Self::sample)`(step_m)`,
    /// with `i` its index there, visited in order up to the first hit. The samples of a leg
    /// for which `leg_may_hit` is false are not computed: a check for one area of the map
    /// (a change) can skip the legs that cannot reach it. The last sample, the end pose, is
    /// always visited.
    pub fn any_sample(
        &self,
        step_m: f64,
        mut leg_may_hit: impl FnMut(&Segment) -> bool,
        mut hit: impl FnMut(usize, Pose) -> bool,
    ) -> bool {
        let Some(step) = self.sample_step(step_m) else {
            return hit(0, self.start_pose());
        };
        let len = self.length_m;
        let mut seg_start = 0.0;
        let mut k = 0usize;
        for seg in &self.segments {
            let l = seg.length();
            let sampler = leg_may_hit(seg).then(|| crate::dubins::Sampler::new(seg));
            loop {
                let s = k as f64 * step;
                if s >= len || s > seg_start + l {
                    break;
                }
                if let Some(sm) = &sampler
                    && hit(k, sm.sample(s - seg_start))
                {
                    return true;
                }
                k += 1;
            }
            seg_start += l;
        }
        hit(k, self.end_pose())
    }

    /// The step [`sample`](Self::sample) takes for `step_m` (at least 1e-7 of the length;
    /// the whole length for a step that is not a positive number), or `None` for a curve of
    /// no length (one sample, no chord). Shared with [`is_clear_as_flown`](Self::is_clear_as_flown),
    /// which must visit the same samples.
    fn sample_step(&self, step_m: f64) -> Option<f64> {
        let len = self.length_m;
        if self.segments.is_empty() || len <= 0.0 {
            return None;
        }
        Some(if step_m.is_finite() && step_m > 0.0 {
            step_m.max(len * 1e-7)
        } else {
            len
        })
    }

    fn pieces(&self) -> Vec<(f64, Piece)> {
        let mut out = Vec::new();
        let mut s0 = 0.0;
        for seg in &self.segments {
            for p in geom::pieces(seg) {
                let len = p.len;
                out.push((s0, p));
                s0 += len;
            }
        }
        out
    }

    /// Progress along the curve and cross-track offset of `point`: `(s_m, cross_track_m)` of
    /// the closest point of the whole curve.
    pub fn project(&self, point: Point) -> (f64, f64) {
        let p = self.closest(point, 0.0, f64::INFINITY);
        (p.s_m, p.cross_track_m)
    }

    /// Like [`Trajectory::project`] but only within `window_m` of a previous progress
    /// `s_hint_m`, so a follower cannot jump to a later stretch that passes close by.
    pub fn project_near(&self, point: Point, s_hint_m: f64, window_m: f64) -> (f64, f64) {
        let p = self.closest(point, s_hint_m - window_m, s_hint_m + window_m);
        (p.s_m, p.cross_track_m)
    }

    /// The closest point to `point` with arc length in `[s_lo, s_hi]`.
    pub fn closest(&self, point: Point, s_lo: f64, s_hi: f64) -> Projection {
        let lo = s_lo.max(0.0);
        let hi = s_hi.min(self.length_m).max(lo);
        let mut best: Option<Projection> = None;
        for (s0, piece) in self.pieces() {
            if s0 > hi || s0 + piece.len < lo {
                continue;
            }
            let local = geom::closest_local(&piece, point, lo - s0, hi - s0);
            let pose = piece.pose_at(local);
            let d = pose.point().dist(point);
            if best.is_none_or(|b| d < b.distance_m) {
                let (sn, cs) = pose.heading_rad.sin_cos();
                let cross = cs * (point.y_m - pose.y_m) - sn * (point.x_m - pose.x_m);
                best = Some(Projection {
                    s_m: s0 + local,
                    cross_track_m: cross,
                    distance_m: d,
                    pose,
                });
            }
        }
        best.unwrap_or_else(|| {
            let pose = self.pose_at(lo);
            Projection {
                s_m: lo,
                cross_track_m: 0.0,
                distance_m: pose.point().dist(point),
                pose,
            }
        })
    }

    /// The first place where the curve touches a no-fly cell or leaves the map (exact, closed
    /// cells), as `(segment index, conflict)`. Use it to re-check a curve after the map changed.
    pub fn first_conflict(&self, grid: &RiskGrid) -> Option<(usize, Conflict)> {
        self.segments
            .iter()
            .enumerate()
            .find_map(|(i, seg)| leg_check(grid, seg, 0.0).err().map(|c| (i, c)))
    }

    /// True when the curve touches no no-fly cell and stays on the map.
    pub fn is_clear(&self, grid: &RiskGrid) -> bool {
        self.keeps_clearance(grid, 0.0)
    }

    /// True when the curve is clear and keeps `clearance_m` metres of room on both sides
    /// from every no-fly cell and the map's edge (exact: the curve and its two parallels at
    /// `+-clearance_m` are walked over closed cells; see [`SmoothTuning::clearance_m`]).
    pub fn keeps_clearance(&self, grid: &RiskGrid, clearance_m: f64) -> bool {
        let field = grid.clearance_field();
        self.segments
            .iter()
            .all(|seg| leg_is_clear(grid, field, seg, clearance_m))
    }

    /// True when the polyline through the curve's poses every `step_m` metres (what a UAV
    /// that samples the curve at that step steers along) touches no no-fly cell. A chord
    /// lies up to `step^2 / (8 r)` inside an arc, so an arc that grazes the corner of a no-fly
    /// cell can be clear while its chords cut the corner.
    ///
    /// Same answer as walking every chord ([`crate::los::segment_is_clear`]), with less work:
    /// - each leg is cut into pieces of one cell of arc length; every point of a piece, and
    ///   every chord from a sample on it, lies within that length plus the step of the
    ///   piece's first point. Where every cell of that square (and one more round it) is on
    ///   the map and flyable, those chords are clear, and their samples are not computed;
    /// - a chord no longer than half a cell only touches cells of the 3 x 3 block around the
    ///   cell of its start: where that block holds no no-fly cell and no map edge the chord
    ///   is clear without walking it.
    pub fn is_clear_as_flown(&self, grid: &RiskGrid, step_m: f64) -> bool {
        let Some(step) = self.sample_step(step_m) else {
            return true; // one sample, no chord
        };
        let len = self.length_m;
        let cs = grid.cell_size_m();
        let piece = cs;
        let reach = piece + step + 1e-6 * cs;
        // Compared squared: a chord a rounding longer than half a cell still stays in the
        // 3 x 3 block round its start cell.
        let short2 = 0.25 * cs * cs;
        let field = grid.clearance_field();
        let mut block: Option<(Cell, bool)> = None;
        // A chord from `a` to `b` (the samples' order), walked unless a shortcut applies.
        let mut chord_clear = |a: Point, b: Point| {
            let (dx, dy) = (b.x_m - a.x_m, b.y_m - a.y_m);
            if dx * dx + dy * dy <= short2
                && let Some(c) = grid.cell_at(a)
            {
                let free = match block {
                    Some((bc, f)) if bc == c => f,
                    _ => {
                        let f = !geom::near_no_fly(grid, c);
                        block = Some((c, f));
                        f
                    }
                };
                if free {
                    return true;
                }
            }
            crate::los::segment_is_clear(grid, a, b)
        };
        // The previous sample, when the chord from it still has to be checked.
        let mut open: Option<Point> = None;
        let mut seg_start = 0.0;
        let mut k = 0usize;
        for seg in &self.segments {
            let l = seg.length();
            let sampler = crate::dubins::Sampler::new(seg);
            let mut far: Option<(usize, bool)> = None;
            loop {
                // The samples of `sample`, in its order.
                let s = k as f64 * step;
                if s >= len || s > seg_start + l {
                    break;
                }
                let t = s - seg_start;
                k += 1;
                let pi = (t.max(0.0) / piece) as usize;
                let is_far = match far {
                    Some((fp, f)) if fp == pi => f,
                    _ => {
                        let p0 = sampler.sample((pi as f64 * piece).min(l)).point();
                        let f = square_is_flyable(grid, field, p0, reach);
                        far = Some((pi, f));
                        f
                    }
                };
                if is_far && open.is_none() {
                    // Every later sample on this piece would end here too: go on from two
                    // steps before the piece's end (or the leg's), which is still on it (the
                    // loop's own tests place the samples from there exactly).
                    let piece_end = seg_start + ((pi + 1) as f64 * piece).min(l);
                    k = k.max(((piece_end / step).floor() as usize).saturating_sub(2));
                    continue;
                }
                let p = sampler.sample(t).point();
                if let Some(a) = open
                    && !chord_clear(a, p)
                {
                    return false;
                }
                open = (!is_far).then_some(p);
            }
            seg_start += l;
        }
        match open {
            Some(a) => chord_clear(a, self.end_pose().point()),
            None => true,
        }
    }

    /// [`is_clear`](Self::is_clear) and [`is_clear_as_flown`](Self::is_clear_as_flown)
    /// together, the same answer with less work for most curves: a chord between samples
    /// spans at most one step of a curve whose turns are no tighter than its smallest
    /// radius `r`, so it strays at most `r (1 - cos(step / 2r))` (the sagitta of an arc one
    /// step long) from the curve. When the curve keeps that much room from every no-fly cell
    /// ([`keeps_clearance`](Self::keeps_clearance), exact walks of its two parallels) every
    /// chord is clear, and no sample is computed; otherwise both checks run.
    pub fn is_clear_both(&self, grid: &RiskGrid, step_m: f64) -> bool {
        if let Some(band) = self.chord_band(grid, step_m)
            && self.keeps_clearance(grid, band)
        {
            return true;
        }
        self.is_clear(grid) && self.is_clear_as_flown(grid, step_m)
    }

    /// The room from no-fly cells that lets [`is_clear_both`](Self::is_clear_both) pass a
    /// curve without its samples: the sagitta of one step on the tightest leg, with a margin.
    /// `None` when the shortcut does not apply (no chord, or a band of half a cell or more).
    fn chord_band(&self, grid: &RiskGrid, step_m: f64) -> Option<f64> {
        let step = self.sample_step(step_m)?;
        let r = self
            .segments
            .iter()
            .map(|s| s.radius_m)
            .fold(f64::INFINITY, f64::min);
        let sag = r * (1.0 - (0.5 * step / r).min(FRAC_PI_2).cos());
        // A margin for rounding; the parallels' walk is exact for bands narrower than a
        // cell (see `los::segment_keeps_clearance`).
        let band = 1.01 * sag + 1e-9 * grid.cell_size_m();
        (band.is_finite() && band < 0.5 * grid.cell_size_m()).then_some(band)
    }

    /// [`is_clear_both`](Self::is_clear_both), the same answer, recorded in the curve
    /// ([`Trajectory::flight_check`]) for the next check; returns the answer and how many
    /// legs were passed on `prior`'s record without a walk.
    ///
    /// `prior`: a curve checked earlier and the change from the grid of its record to `grid`
    /// ([`DiffMap::stamps`]). A leg this curve keeps from it bit for bit, and that no changed
    /// cell can come near, touches the same cells as when it was recorded clear with the same
    /// band, and those cells are as they were: its answer is known. Every other leg is walked.
    /// A leg's answer depends on the no-fly cells its walks touch only (the clearance field's
    /// shortcuts give the walks' answers), and these lie within [`leg_may_reach_box`] of it.
    pub fn check_for_flight(
        &mut self,
        grid: &RiskGrid,
        step_m: f64,
        prior: Option<(&Trajectory, &DiffMap)>,
    ) -> (bool, usize) {
        self.flight_check = FlightCheck::default();
        let mut reused = 0;
        if let Some(band) = self.chord_band(grid, step_m) {
            let known = prior.filter(|(old, diff)| {
                diff.stamps().is_some_and(|(from, to)| {
                    to == grid.stamp() && old.flight_check.0 == Some((from, band.to_bits()))
                })
            });
            let changed = known.and_then(|(_, diff)| diff.bbox());
            // The old legs' bits, sorted, when the record can be used.
            let old_legs = known.map(|(old, _)| {
                let mut b: Vec<[u64; 8]> = old.segments.iter().map(DubinsPath::bits).collect();
                b.sort_unstable();
                b
            });
            let field = grid.clearance_field();
            let clear = self.segments.iter().all(|seg| {
                if let Some(old) = &old_legs
                    && old.binary_search(&seg.bits()).is_ok()
                    && changed.is_none_or(|bb| !leg_may_reach_box(grid, seg, band, bb))
                {
                    reused += 1;
                    return true;
                }
                leg_is_clear(grid, field, seg, band)
            });
            if clear {
                self.flight_check = FlightCheck(Some((grid.stamp(), band.to_bits())));
                return (true, reused);
            }
        }
        (
            self.is_clear(grid) && self.is_clear_as_flown(grid, step_m),
            reused,
        )
    }

    /// Whether the curve from `s_m` metres on touches no no-fly cell and stays on the map
    /// (checked by whole legs: the leg at `s_m` is checked from its start).
    pub fn is_clear_from(&self, grid: &RiskGrid, s_m: f64) -> bool {
        self.keeps_clearance_from(grid, s_m, 0.0)
    }

    /// [`Trajectory::is_clear_from`] that also asks for `clearance_m` metres of room
    /// ([`Trajectory::keeps_clearance`]) on the legs ahead.
    pub fn keeps_clearance_from(&self, grid: &RiskGrid, s_m: f64, clearance_m: f64) -> bool {
        self.keeps_clearance_from_where(grid, s_m, clearance_m, |_| true)
    }

    /// [`Trajectory::keeps_clearance_from`] on the legs ahead for which `check` is true
    /// only: a check after a map change need not look at legs that cannot come near it.
    pub fn keeps_clearance_from_where(
        &self,
        grid: &RiskGrid,
        s_m: f64,
        clearance_m: f64,
        check: impl FnMut(&Segment) -> bool,
    ) -> bool {
        self.legs_ahead_keep(grid, s_m, check, |_, _| clearance_m)
    }

    /// Whether every leg ahead of `s_m` for which `check` is true keeps the clearance
    /// `owed(i, leg)` ([`leg_is_clear`]); a leg is ahead when it ends at `s_m` or later.
    fn legs_ahead_keep(
        &self,
        grid: &RiskGrid,
        s_m: f64,
        mut check: impl FnMut(&Segment) -> bool,
        mut owed: impl FnMut(usize, &Segment) -> f64,
    ) -> bool {
        let field = grid.clearance_field();
        let mut start = 0.0;
        self.segments.iter().enumerate().all(|(i, seg)| {
            let end = start + seg.length();
            let ahead = end >= s_m;
            start = end;
            !ahead || !check(seg) || leg_is_clear(grid, field, seg, owed(i, seg))
        })
    }

    /// [`Trajectory::keeps_clearance`] as the smoother asks it of a curve: a short first or
    /// last leg ([`end_leg_is_short`]) owes only [`end_clearance_m`] of the curve's first or
    /// last point.
    pub fn keeps_room(&self, grid: &RiskGrid, clearance_m: f64) -> bool {
        self.keeps_room_from_where(grid, 0.0, clearance_m, |_| true)
    }

    /// [`Trajectory::keeps_clearance_from_where`] with the ends' allowance of
    /// [`Trajectory::keeps_room`]: the check of a held curve's room.
    pub fn keeps_room_from_where(
        &self,
        grid: &RiskGrid,
        s_m: f64,
        clearance_m: f64,
        check: impl FnMut(&Segment) -> bool,
    ) -> bool {
        let n = self.segments.len();
        // The ends' room is measured only when an end leg is checked (a change far from them
        // checks none), at the input points the smoother measured it at, bit for bit.
        let mut ends: Option<EndRoom> = None;
        self.legs_ahead_keep(grid, s_m, check, |i, seg| {
            if i != 0 && i + 1 != n {
                return clearance_m;
            }
            let ends = ends.get_or_insert_with(|| {
                EndRoom::new(
                    grid,
                    self.waypoints.first().map(|w| w.point()),
                    self.waypoints.last().map(|w| w.point()),
                    clearance_m,
                )
            });
            ends.for_leg(grid, clearance_m, seg, i, n)
        })
    }

    /// The exact risk integral along the curve on `grid`; `None` if it leaves the map.
    pub fn risk_integral(&self, grid: &RiskGrid) -> Option<f64> {
        self.segments.iter().map(|s| leg_cost(grid, s)).sum()
    }
}

/// Whether every cell that a point within `r` metres (per axis) of `p` can touch, and one
/// more cell round them, is on the map and flyable. The clearance field answers most
/// calls: the block lies within `floor(r / cs) + 3` cells of `p`'s cell (see
/// [`RiskGrid::clear_within`]) and holds every cell within `floor(r / cs) + 1` of it; only
/// in between are the cells scanned.
fn square_is_flyable(grid: &RiskGrid, field: &[u8], p: Point, r: f64) -> bool {
    if grid.clear_within(field, p, r) {
        return true;
    }
    let cs = grid.cell_size_m();
    if let Some(c) = grid.cell_at(p)
        && r >= 0.0
        && (field[grid.index(c)] as f64) <= (r / cs).floor() + 1.0
    {
        return false;
    }
    square_scan(grid, p, r)
}

/// [`square_is_flyable`] by scanning the block.
fn square_scan(grid: &RiskGrid, p: Point, r: f64) -> bool {
    let cs = grid.cell_size_m();
    let h = grid.height() as f64;
    let (u0, u1) = ((p.x_m - r) / cs, (p.x_m + r) / cs);
    let (w0, w1) = (h - (p.y_m + r) / cs, h - (p.y_m - r) / cs);
    if !(u0.is_finite() && u1.is_finite() && w0.is_finite() && w1.is_finite()) {
        return false;
    }
    let (c0, c1) = (
        crate::grid::floor_to_i64(u0) - 1,
        crate::grid::floor_to_i64(u1) + 1,
    );
    let (r0, r1) = (
        crate::grid::floor_to_i64(w0) - 1,
        crate::grid::floor_to_i64(w1) + 1,
    );
    if c0 < 0 || r0 < 0 || c1 >= grid.width() as i64 || r1 >= grid.height() as i64 {
        return false;
    }
    (r0..=r1).all(|y| (c0..=c1).all(|x| !grid.is_no_fly(Cell::new(x as u32, y as u32))))
}

fn leg_cost(grid: &RiskGrid, path: &DubinsPath) -> Option<f64> {
    geom::pieces(path)
        .iter()
        .map(|p| geom::risk_integral(grid, p))
        .sum()
}

/// Step at which deviations are measured: fine against both the cells and the turns.
fn deviation_step(grid: &RiskGrid, radius: f64) -> f64 {
    (grid.cell_size_m() / 8.0).min(radius / 8.0)
}

/// Largest distance from a leg to its chord `a -> b` (exact).
fn leg_deviation(path: &DubinsPath, a: Point, b: Point) -> f64 {
    geom::pieces(path)
        .iter()
        .map(|p| geom::max_dist_to_segment(p, a, b))
        .fold(0.0, f64::max)
}

/// Whether a leg and its parallels at `+-clearance_m` touch no no-fly cell and stay on the
/// map: [`leg_check`]'s answer without its cost, so that a piece whose every cell within
/// reach is flyable by the clearance `field` is passed without walking it (every point of a
/// piece lies within half its length of its middle).
fn leg_is_clear(grid: &RiskGrid, field: &[u8], path: &DubinsPath, clearance_m: f64) -> bool {
    geom::pieces(path).iter().all(|piece| {
        let half = 0.5 * piece.len;
        grid.clear_within(
            field,
            piece.pose_at(half).point(),
            half + clearance_m.max(0.0),
        ) || geom::piece_keeps_clearance(grid, piece, clearance_m)
    })
}

/// Whether a point within `margin_m` of the leg (on a parallel at that distance, say) may lie
/// in a cell of the box `bb` (`(x0, y0, x1, y1)`, inclusive). Every point of a leg lies within
/// its length of its start along either axis, so with `R` that distance in cells, a point
/// lies in a column (or row) at most `floor(R) + 1` from the start's cell (the start lies in
/// the closed cell [`RiskGrid::cell_at`] gives), and a closed-cell touch (within
/// `los::TOUCH_EPS` of a boundary) reaches one more: `floor(R) + 2`. A leg that starts off
/// the map may reach anything.
pub fn leg_may_reach_box(
    grid: &RiskGrid,
    leg: &Segment,
    margin_m: f64,
    bb: (u32, u32, u32, u32),
) -> bool {
    let Some(c) = grid.cell_at(leg.start.point()) else {
        return true;
    };
    let reach = (leg.length() + margin_m.max(0.0)) / grid.cell_size_m();
    let r = reach.min(f64::from(u32::MAX) / 4.0) as u32 + 2;
    c.x.saturating_sub(r) <= bb.2
        && bb.0 <= c.x.saturating_add(r)
        && c.y.saturating_sub(r) <= bb.3
        && bb.1 <= c.y.saturating_add(r)
}

/// [`leg_deviation`], from the memo when there is one.
fn shared_leg_deviation(memo: Option<&RepairMemo>, path: &DubinsPath, a: Point, b: Point) -> f64 {
    match memo {
        Some(m) => m.leg_deviation(path, a, b, || leg_deviation(path, a, b)),
        None => leg_deviation(path, a, b),
    }
}

/// [`leg_check`], from the memo when there is one.
fn shared_leg_check(
    memo: Option<&RepairMemo>,
    grid: &RiskGrid,
    path: &DubinsPath,
    clearance_m: f64,
) -> Result<f64, Conflict> {
    match memo {
        Some(m) => m.leg_check(path, clearance_m, || leg_check(grid, path, clearance_m)),
        None => leg_check(grid, path, clearance_m),
    }
}

/// The exact risk integral of a leg, or where it (or one of its parallels at
/// `+-clearance_m`) touches a no-fly cell or leaves the map.
fn leg_check(grid: &RiskGrid, path: &DubinsPath, clearance_m: f64) -> Result<f64, Conflict> {
    let mut total = 0.0;
    for piece in geom::pieces(path) {
        match geom::check_piece_with_clearance(grid, &piece, clearance_m) {
            Ok(c) => total += c,
            Err((cell, at)) => {
                return Err(Conflict {
                    cell,
                    x_m: at.x_m,
                    y_m: at.y_m,
                });
            }
        }
    }
    Ok(total)
}

#[derive(Debug, Clone, Copy)]
enum Failure {
    Conflict(Conflict),
    /// Safe, but strays `dev` metres from the chord; `cost` is its risk integral.
    Deviation {
        dev: f64,
        cost: f64,
    },
}

#[derive(Debug, Clone, Copy)]
enum State {
    Unknown,
    Good { cost: f64 },
    Bad(Failure),
}

#[derive(Debug, Clone)]
struct Edge {
    /// Solved when the chain programme first needs it (`None` before): most heading pairs are
    /// never needed, since no Dubins path is shorter than the chord (see `best_chain`).
    path: Option<DubinsPath>,
    state: State,
}

/// A waypoint of the working list.
#[derive(Debug, Clone)]
struct Wp {
    p: Point,
    headings: Vec<f64>,
}

/// A leg of the working list: from waypoint `i` to `i + 1`.
#[derive(Debug, Clone)]
struct Leg {
    radius: f64,
    /// The input polyline segment this leg lies on.
    orig: usize,
    /// The deviation cap was given up for this leg (the last resort before an error).
    cap_relaxed: bool,
    /// `edges[a * k_next + b]`: heading `a` at the start to heading `b` at the end.
    edges: Vec<Edge>,
}

impl Leg {
    /// Whether an edge in `state` may be used: unchecked ones only while searching.
    fn admits(&self, state: State, unchecked_ok: bool) -> bool {
        match state {
            State::Unknown => unchecked_ok,
            State::Good { .. } => true,
            State::Bad(Failure::Deviation { .. }) => self.cap_relaxed,
            State::Bad(Failure::Conflict(_)) => false,
        }
    }
}

fn direction(a: Point, b: Point) -> f64 {
    (b.y_m - a.y_m).atan2(b.x_m - a.x_m)
}

/// Candidate headings at an interior waypoint: `k` evenly spread between the incoming and the
/// outgoing direction, the bisector first (ties in the programme go to earlier candidates).
fn interior_headings(incoming: f64, outgoing: f64, k: u32) -> Vec<f64> {
    let turn = wrap_pi(outgoing - incoming);
    let mut fr: Vec<f64> = if k <= 1 {
        vec![0.5]
    } else {
        (0..k).map(|i| i as f64 / (k - 1) as f64).collect()
    };
    fr.sort_by(|a, b| (a - 0.5).abs().total_cmp(&(b - 0.5).abs()));
    let mut out: Vec<f64> = Vec::with_capacity(fr.len());
    for f in fr {
        let h = wrap_pi(incoming + turn * f);
        if !out.iter().any(|&o| wrap_pi(o - h).abs() < 1e-9) {
            out.push(h);
        }
    }
    out
}

struct Smoother<'a> {
    grid: &'a RiskGrid,
    /// Dubins solutions and leg checks shared with the other repairs of a map change.
    memo: Option<&'a RepairMemo>,
    opts: &'a SmoothOptions,
    tuning: &'a SmoothTuning,
    cap: f64,
    wps: Vec<Wp>,
    legs: Vec<Leg>,
    inserted: usize,
    cut: usize,
    /// The chain programme's per-layer best costs and back pointers, valid up to layer
    /// `dirty` (legs before it have not changed since they were computed).
    cost: Vec<Vec<f64>>,
    back: Vec<Vec<usize>>,
    dirty: usize,
    /// What the legs at the curve's first and last points owe (those of a stretch that ends
    /// on a kept leg owe the whole clearance).
    ends: EndRoom,
}

impl Smoother<'_> {
    /// The clearance leg `j` must keep when it is `path`.
    fn leg_clearance(&self, j: usize, path: &DubinsPath) -> f64 {
        self.ends
            .for_leg(self.grid, self.tuning.clearance_m, path, j, self.legs.len())
    }

    /// The edges of leg `j` at `radius`, unsolved but the first: solving it checks the inputs
    /// (radius, points) every pair shares, so that a bad input is an error here.
    fn build_edges(&self, j: usize, radius: f64) -> Result<Vec<Edge>, DubinsError> {
        let (a, b) = (&self.wps[j], &self.wps[j + 1]);
        let n = a.headings.len() * b.headings.len();
        let mut out = vec![
            Edge {
                path: None,
                state: State::Unknown,
            };
            n
        ];
        out[0].path = Some(self.solve(
            Pose::at(a.p, a.headings[0]),
            Pose::at(b.p, b.headings[0]),
            radius,
        )?);
        Ok(out)
    }

    /// The shortest Dubins path from `qa` to `qb`, from the memo when there is one.
    fn solve(&self, qa: Pose, qb: Pose, radius: f64) -> Result<DubinsPath, DubinsError> {
        let solve = || DubinsPath::shortest(qa, qb, radius);
        match self.memo {
            Some(m) => m.dubins(qa, qb, radius, solve),
            None => solve(),
        }
    }

    /// The path of edge `idx` of leg `j`, solved now if it was not yet.
    fn edge_path(&mut self, j: usize, idx: usize) -> Result<DubinsPath, DubinsError> {
        if let Some(p) = self.legs[j].edges[idx].path {
            return Ok(p);
        }
        let (wa, wb) = (&self.wps[j], &self.wps[j + 1]);
        let kb = wb.headings.len();
        let (qa, qb) = (
            Pose::at(wa.p, wa.headings[idx / kb]),
            Pose::at(wb.p, wb.headings[idx % kb]),
        );
        let p = self.solve(qa, qb, self.legs[j].radius)?;
        self.legs[j].edges[idx].path = Some(p);
        Ok(p)
    }

    fn evaluate(&self, j: usize, path: &DubinsPath) -> State {
        match shared_leg_check(self.memo, self.grid, path, self.leg_clearance(j, path)) {
            Err(c) => State::Bad(Failure::Conflict(c)),
            Ok(cost) => {
                let dev = shared_leg_deviation(self.memo, path, self.wps[j].p, self.wps[j + 1].p);
                if dev > self.cap {
                    State::Bad(Failure::Deviation { dev, cost })
                } else {
                    State::Good { cost }
                }
            }
        }
    }

    /// Shortest chain of headings over edges not known to be bad: the heading index at each
    /// waypoint, or `Err(j)` for the first leg that no chain can cross. Layers up to
    /// `self.dirty` are kept from the previous run, since nothing before them changed.
    ///
    /// An edge is solved only when it could improve its end's best cost: a Dubins path is
    /// never shorter than its chord, so when `cost + chord` does not beat the best cost of
    /// the end heading the edge cannot either (a margin on the chord covers rounding), and
    /// the result is the one of solving every edge.
    fn best_chain(&mut self) -> Result<Result<Vec<usize>, usize>, DubinsError> {
        let n = self.wps.len();
        if self.cost.is_empty() {
            self.cost.push(vec![0.0; self.wps[0].headings.len()]);
            self.back.push(vec![0; self.wps[0].headings.len()]);
        }
        let from = self.dirty.min(self.cost.len() - 1);
        self.cost.truncate(from + 1);
        self.back.truncate(from + 1);
        for j in from..n - 1 {
            let kb = self.wps[j + 1].headings.len();
            let chord = self.wps[j].p.dist(self.wps[j + 1].p) * (1.0 - 1e-9);
            let mut c = vec![f64::INFINITY; kb];
            let mut bk = vec![usize::MAX; kb];
            // Cheapest start headings first, so that the bound cuts early; equal totals go
            // to the lower heading index, as in a scan in index order (the tests' reference:
            // index order, every edge solved).
            let reference = solve_every_edge();
            let mut order: Vec<usize> = (0..self.cost[j].len())
                .filter(|&a| self.cost[j][a].is_finite())
                .collect();
            if !reference {
                order.sort_by(|&x, &y| self.cost[j][x].total_cmp(&self.cost[j][y]).then(x.cmp(&y)));
            }
            for a in order {
                let ca = self.cost[j][a];
                for b in 0..kb {
                    let idx = a * kb + b;
                    let beats = |v: f64| v < c[b] || (!reference && v == c[b] && a < bk[b]);
                    if (!reference && !beats(ca + chord))
                        || !self.legs[j].admits(self.legs[j].edges[idx].state, true)
                    {
                        continue;
                    }
                    let v = ca + self.edge_path(j, idx)?.length();
                    if beats(v) {
                        c[b] = v;
                        bk[b] = a;
                    }
                }
            }
            for x in &mut bk {
                if *x == usize::MAX {
                    *x = 0;
                }
            }
            if c.iter().all(|v| !v.is_finite()) {
                self.dirty = j;
                return Ok(Err(j));
            }
            self.cost.push(c);
            self.back.push(bk);
        }
        self.dirty = n - 1;
        let last = &self.cost[n - 1];
        let mut b = (0..last.len())
            .min_by(|&x, &y| last[x].total_cmp(&last[y]))
            .unwrap_or(0);
        let mut chain = vec![0; n];
        for i in (0..n).rev() {
            chain[i] = b;
            b = self.back[i][b];
        }
        Ok(Ok(chain))
    }

    /// The failure of leg `j` to report: that of its shortest edge that was refused.
    fn failure_of(&self, j: usize) -> SmoothError {
        let leg = &self.legs[j];
        let worst = leg
            .edges
            .iter()
            .filter_map(|e| match e.state {
                // Over-cap edges were allowed once the cap was given up: not the reason.
                State::Bad(Failure::Deviation { .. }) if leg.cap_relaxed => None,
                // A refused edge was checked, so solved.
                State::Bad(f) => Some((e.path.map_or(f64::INFINITY, |p| p.length()), f)),
                _ => None,
            })
            .min_by(|x, y| x.0.total_cmp(&y.0));
        match worst.map(|w| w.1) {
            Some(Failure::Deviation { dev, .. }) => SmoothError::DeviationCap {
                leg: leg.orig,
                radius_m: leg.radius,
                deviation_m: dev,
                cap_m: self.cap,
            },
            Some(Failure::Conflict(conflict)) => SmoothError::Unsafe {
                leg: leg.orig,
                radius_m: leg.radius,
                inserted: self.inserted,
                conflict,
            },
            None => SmoothError::Unsafe {
                leg: leg.orig,
                radius_m: leg.radius,
                inserted: self.inserted,
                conflict: Conflict {
                    cell: None,
                    x_m: self.wps[j].p.x_m,
                    y_m: self.wps[j].p.y_m,
                },
            },
        }
    }

    fn fresh_leg(&self, orig: usize) -> Leg {
        Leg {
            radius: self.opts.turn_radius_m,
            orig,
            cap_relaxed: false,
            edges: Vec::new(),
        }
    }

    fn budget_left(&self) -> bool {
        self.inserted + self.cut < self.tuning.max_inserted_waypoints as usize
    }

    /// One repair step on leg `j`, in order of preference: a smaller radius; a mid-point
    /// waypoint; cutting the corner at one of its ends; giving up the deviation cap. `false`
    /// when none applies.
    fn repair(&mut self, j: usize) -> Result<bool, SmoothError> {
        let min = self.opts.min_turn_radius_m;
        let r = self.legs[j].radius;
        if r > min {
            let next = if r * RADIUS_STEP < min * 1.0001 {
                min
            } else {
                r * RADIUS_STEP
            };
            self.legs[j].radius = next;
            self.legs[j].edges = self.build_edges(j, next)?;
            return Ok(true);
        }
        let (a, b) = (self.wps[j].p, self.wps[j + 1].p);
        // A mid-point only helps a leg long enough to hold two turns.
        if self.budget_left() && a.dist(b) >= (2.0 * min).max(self.grid.cell_size_m() / 4.0) {
            self.split(j)?;
            return Ok(true);
        }
        if self.tuning.cut_corners && self.budget_left() {
            // The sharper end first: that is where the turn does not fit.
            let mut ends: Vec<usize> = [j, j + 1]
                .into_iter()
                .filter(|&i| i > 0 && i + 1 < self.wps.len())
                .collect();
            ends.sort_by(|&x, &y| self.turn_at(y).total_cmp(&self.turn_at(x)));
            for i in ends {
                if self.turn_at(i) > 1e-6 && self.cut_corner(i)? {
                    return Ok(true);
                }
            }
        }
        let leg = &self.legs[j];
        let over_cap_only = leg
            .edges
            .iter()
            .any(|e| matches!(e.state, State::Bad(Failure::Deviation { .. })));
        if !self.tuning.strict_deviation_cap && !leg.cap_relaxed && over_cap_only {
            self.legs[j].cap_relaxed = true;
            return Ok(true);
        }
        Ok(false)
    }

    /// Absolute turn angle of the polyline at working waypoint `i`.
    fn turn_at(&self, i: usize) -> f64 {
        let (p, v, n) = (self.wps[i - 1].p, self.wps[i].p, self.wps[i + 1].p);
        wrap_pi(direction(v, n) - direction(p, v)).abs()
    }

    /// Inserts the mid-point of leg `j`, heading along the leg.
    fn split(&mut self, j: usize) -> Result<(), SmoothError> {
        let (a, b) = (self.wps[j].p, self.wps[j + 1].p);
        let orig = self.legs[j].orig;
        self.wps.insert(
            j + 1,
            Wp {
                p: a.lerp(b, 0.5),
                headings: vec![direction(a, b)],
            },
        );
        self.inserted += 1;
        self.legs[j] = self.fresh_leg(orig);
        self.legs.insert(j + 1, self.fresh_leg(orig));
        self.legs[j].edges = self.build_edges(j, self.opts.turn_radius_m)?;
        self.legs[j + 1].edges = self.build_edges(j + 1, self.opts.turn_radius_m)?;
        Ok(())
    }

    /// Replaces interior waypoint `i` by two points on its segments, `d` from it, when the
    /// straight between them is clear (so the polyline stays flyable). The chamfer is kept
    /// within half the deviation cap of the vertex.
    fn cut_corner(&mut self, i: usize) -> Result<bool, SmoothError> {
        let (p, v, n) = (self.wps[i - 1].p, self.wps[i].p, self.wps[i + 1].p);
        let (lp, ln) = (p.dist(v), v.dist(n));
        // The chamfer lies d * sin(turn / 2) from the vertex.
        let off = (0.5 * self.turn_at(i)).sin().max(1e-3);
        let mut d = (0.45 * lp.min(ln)).min(0.5 * self.cap / off);
        let floor = self.grid.cell_size_m() / 16.0;
        while d >= floor {
            let a = v.lerp(p, d / lp);
            let b = v.lerp(n, d / ln);
            if crate::los::segment_is_clear(self.grid, a, b) {
                let k = self.tuning.heading_candidates;
                let ab = direction(a, b);
                self.wps[i] = Wp {
                    p: a,
                    headings: interior_headings(direction(p, v), ab, k),
                };
                self.wps.insert(
                    i + 1,
                    Wp {
                        p: b,
                        headings: interior_headings(ab, direction(v, n), k),
                    },
                );
                self.cut += 1;
                self.dirty = self.dirty.min(i - 1);
                let (o_in, o_out) = (self.legs[i - 1].orig, self.legs[i].orig);
                self.legs[i - 1] = self.fresh_leg(o_in);
                self.legs[i] = self.fresh_leg(o_out);
                self.legs.insert(i, self.fresh_leg(o_in));
                for leg in [i - 1, i, i + 1] {
                    self.legs[leg].edges = self.build_edges(leg, self.opts.turn_radius_m)?;
                }
                return Ok(true);
            }
            d *= 0.5;
        }
        Ok(false)
    }

    fn run(&mut self) -> Result<Vec<usize>, SmoothError> {
        loop {
            match self.best_chain()? {
                Ok(chain) => {
                    let mut all_good = true;
                    for j in 0..self.legs.len() {
                        let kb = self.wps[j + 1].headings.len();
                        let idx = chain[j] * kb + chain[j + 1];
                        if let State::Unknown = self.legs[j].edges[idx].state {
                            let path = self.edge_path(j, idx)?;
                            let st = self.evaluate(j, &path);
                            self.legs[j].edges[idx].state = st;
                        }
                        if !self.legs[j].admits(self.legs[j].edges[idx].state, false) {
                            all_good = false;
                            self.dirty = self.dirty.min(j);
                        }
                    }
                    if all_good {
                        return Ok(chain);
                    }
                }
                Err(j) => {
                    self.dirty = self.dirty.min(j);
                    if !self.repair(j)? {
                        return Err(self.failure_of(j));
                    }
                }
            }
        }
    }
}

#[cfg(test)]
thread_local! {
    /// Tests: solve every edge the chain programme looks at (no chord bound), the reference
    /// the bounded programme must equal.
    static SOLVE_EVERY_EDGE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

#[cfg(test)]
fn solve_every_edge() -> bool {
    SOLVE_EVERY_EDGE.with(|c| c.get())
}

#[cfg(not(test))]
#[inline(always)]
fn solve_every_edge() -> bool {
    false
}

/// Each radius repair step multiplies the radius by this (until the minimum).
const RADIUS_STEP: f64 = 0.7;

/// Smooths `points` (normally the post-optimized polyline) into a curve of turn radius
/// `opts.turn_radius_m` through every point, repaired where needed so that it touches no
/// no-fly cell; see the module docs. Uses the default [`SmoothTuning`].
pub fn smooth_path(
    grid: &RiskGrid,
    points: &[Point],
    opts: &SmoothOptions,
) -> Result<Trajectory, SmoothError> {
    smooth_path_with(grid, points, opts, &SmoothTuning::default())
}

/// [`smooth_path`] with explicit tuning.
pub fn smooth_path_with(
    grid: &RiskGrid,
    points: &[Point],
    opts: &SmoothOptions,
    tuning: &SmoothTuning,
) -> Result<Trajectory, SmoothError> {
    smooth_path_shared(grid, points, opts, tuning, None)
}

/// [`smooth_path_with`], taking Dubins solutions and leg checks from `memo` (one map
/// change's, [`crate::memo`]) where an earlier smoothing on this grid made them. The curve is
/// the one computed without it; a memo made for another grid is ignored.
pub fn smooth_path_shared(
    grid: &RiskGrid,
    points: &[Point],
    opts: &SmoothOptions,
    tuning: &SmoothTuning,
    memo: Option<&RepairMemo>,
) -> Result<Trajectory, SmoothError> {
    let memo = memo.filter(|m| m.is_for(grid));
    smooth_legs_with(
        grid,
        points,
        opts,
        tuning,
        Deviation::Measure,
        memo,
        (true, true),
    )
    .map(|(t, _)| t)
}

/// [`smooth_path_with`], also returning for each leg the index of the input segment it
/// stands for.
#[cfg(test)]
fn smooth_legs(
    grid: &RiskGrid,
    points: &[Point],
    opts: &SmoothOptions,
    tuning: &SmoothTuning,
) -> Result<(Trajectory, Vec<usize>), SmoothError> {
    smooth_legs_with(
        grid,
        points,
        opts,
        tuning,
        Deviation::Measure,
        None,
        (true, true),
    )
}

/// Whether [`smooth_legs_with`] measures the curve's deviation from its polyline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Deviation {
    Measure,
    /// `max_deviation_m` is NaN: the caller measures a larger curve this one is part of.
    Skip,
}

fn smooth_legs_with(
    grid: &RiskGrid,
    points: &[Point],
    opts: &SmoothOptions,
    tuning: &SmoothTuning,
    deviation: Deviation,
    memo: Option<&RepairMemo>,
    at_ends: (bool, bool),
) -> Result<(Trajectory, Vec<usize>), SmoothError> {
    opts.validate()?;
    tuning.validate(opts)?;
    if points.is_empty() {
        return Err(SmoothError::Empty);
    }
    for (index, p) in points.iter().enumerate() {
        if !(p.x_m.is_finite() && p.y_m.is_finite()) {
            return Err(SmoothError::NonFinite {
                index,
                x_m: p.x_m,
                y_m: p.y_m,
            });
        }
        if !grid.contains_point(*p) {
            return Err(SmoothError::WaypointOutside {
                index,
                x_m: p.x_m,
                y_m: p.y_m,
            });
        }
        match geom::no_fly_at(grid, *p) {
            Ok(None) => {}
            Ok(Some(cell)) => {
                return Err(SmoothError::WaypointNoFly {
                    index,
                    x_m: p.x_m,
                    y_m: p.y_m,
                    cell,
                });
            }
            Err(()) => {
                return Err(SmoothError::WaypointOutside {
                    index,
                    x_m: p.x_m,
                    y_m: p.y_m,
                });
            }
        }
    }
    // Drop repeated points; remember which input segment each kept segment stands for.
    let eps = 1e-9 * grid.cell_size_m();
    let mut kept: Vec<(Point, usize)> = vec![(points[0], 0)];
    for (i, &p) in points.iter().enumerate().skip(1) {
        if p.dist(kept[kept.len() - 1].0) > eps {
            kept.push((p, i));
        }
    }
    let n = kept.len();
    if n == 1 {
        return Ok((
            Trajectory::single_point(Pose::at(
                kept[0].0,
                wrap_pi(tuning.start_heading_rad.unwrap_or(0.0)),
            )),
            Vec::new(),
        ));
    }
    let mut wps: Vec<Wp> = Vec::with_capacity(n);
    for i in 0..n {
        let p = kept[i].0;
        let headings = if i == 0 {
            vec![wrap_pi(
                tuning
                    .start_heading_rad
                    .unwrap_or_else(|| direction(p, kept[1].0)),
            )]
        } else if i == n - 1 {
            vec![wrap_pi(
                tuning
                    .goal_heading_rad
                    .unwrap_or_else(|| direction(kept[n - 2].0, p)),
            )]
        } else {
            interior_headings(
                direction(kept[i - 1].0, p),
                direction(p, kept[i + 1].0),
                tuning.heading_candidates,
            )
        };
        wps.push(Wp { p, headings });
    }
    let mut sm = Smoother {
        grid,
        memo,
        opts,
        tuning,
        cap: tuning.deviation_cap_m(opts),
        wps,
        legs: Vec::with_capacity(n - 1),
        inserted: 0,
        cut: 0,
        cost: Vec::new(),
        back: Vec::new(),
        dirty: 0,
        ends: EndRoom::new(
            grid,
            at_ends.0.then_some(kept[0].0),
            at_ends.1.then_some(kept[n - 1].0),
            tuning.clearance_m,
        ),
    };
    for j in 0..n - 1 {
        // The input segment of kept leg j ends at input point kept[j+1].1.
        sm.legs.push(Leg {
            radius: opts.turn_radius_m,
            orig: kept[j + 1].1 - 1,
            cap_relaxed: false,
            edges: Vec::new(),
        });
        sm.legs[j].edges = sm.build_edges(j, opts.turn_radius_m)?;
    }
    let chain = sm.run()?;

    let mut segments = Vec::with_capacity(sm.legs.len());
    let mut cost = 0.0;
    let mut over_cap_legs = 0;
    for j in 0..sm.legs.len() {
        let kb = sm.wps[j + 1].headings.len();
        let idx = chain[j] * kb + chain[j + 1];
        let path = sm.edge_path(j, idx)?;
        let (leg, e) = (&sm.legs[j], &sm.legs[j].edges[idx]);
        match e.state {
            State::Good { cost: c } => cost += c,
            State::Bad(Failure::Deviation { cost: c, .. }) if leg.cap_relaxed => {
                cost += c;
                over_cap_legs += 1;
            }
            _ => unreachable!("run() returns only chains of checked, admitted legs"),
        }
        segments.push(path);
    }
    let waypoints: Vec<Pose> = sm
        .wps
        .iter()
        .zip(&chain)
        .map(|(w, &h)| Pose::at(w.p, w.headings[h]))
        .collect();
    let min_radius_used_m = sm.legs.iter().map(|l| l.radius).fold(f64::MAX, f64::min);
    let step = deviation_step(grid, min_radius_used_m);
    let orig_of: Vec<usize> = sm.legs.iter().map(|l| l.orig).collect();
    let max_deviation_m = match deviation {
        Deviation::Measure => deviation_to_polyline(points, &segments, &orig_of, step),
        Deviation::Skip => f64::NAN,
    };
    Ok((
        Trajectory {
            length_m: segments.iter().map(DubinsPath::length).sum(),
            segments,
            waypoints,
            max_deviation_m,
            deviation_step_m: step,
            cost,
            inserted_waypoints: sm.inserted,
            cut_corners: sm.cut,
            over_cap_legs,
            min_radius_used_m,
            flight_check: FlightCheck::default(),
        },
        orig_of,
    ))
}

/// Input vertices kept fixed on each side of the changed part of a path when re-smoothing
/// it ([`smooth_spliced`]): the legs into and out of the change are smoothed again too, so
/// the new stretch is not forced through the old headings right at its ends.
const SPLICE_MARGIN: usize = 1;

/// How [`smooth_spliced`] built its curve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpliceReport {
    /// Legs of the old curve kept before the stretch, from the UAV's pose on (the first is
    /// the rest of the leg it is on).
    pub kept_before: usize,
    /// Legs smoothed anew (the stretch).
    pub smoothed_legs: usize,
    /// Legs of the old curve kept after the stretch, to the goal.
    pub kept_after: usize,
}

/// Re-smooths a path after a repair changed part of it, keeping the old curve where the path
/// did not change.
///
/// `old` is the curve of `old_points` (the polyline it was smoothed from, with no corner
/// cut), and the UAV is `from_s_m` metres along it. `points` is the new polyline from the
/// UAV's pose at `from_s_m` (its first point) to the goal. Where `points` begins and ends with
/// the same vertices as the old polyline, the old legs between them are kept (the one the UAV
/// is on from `from_s_m`); only the stretch between the last kept vertex before the change and
/// the first after it (plus one vertex each side) is smoothed, from and to the
/// old curve's poses there. Every kept leg is checked again on `grid` (exactly, like every leg
/// the smoother makes), and the result's figures (cost, length, deviation from `points`,
/// inserted waypoints, legs over the cap) are those of the whole new curve.
///
/// Falls back to smoothing all of `points` ([`smooth_path_with`], the report is then `None`)
/// when nothing can be kept, a kept leg now touches a no-fly cell, or the stretch cannot be
/// smoothed between the old poses. `tuning`'s start heading should be the UAV's (the old
/// curve's at `from_s_m`); its goal heading is used when the end is smoothed anew.
pub fn smooth_spliced(
    grid: &RiskGrid,
    old: &Trajectory,
    old_points: &[Point],
    from_s_m: f64,
    points: &[Point],
    opts: &SmoothOptions,
    tuning: &SmoothTuning,
) -> Result<(Trajectory, Option<SpliceReport>), SmoothError> {
    smooth_spliced_shared(grid, old, old_points, from_s_m, points, opts, tuning, None)
}

/// [`smooth_spliced`] with a map change's memo, as [`smooth_path_shared`]: the same curve,
/// with the Dubins solutions and leg checks (kept legs included) that an earlier smoothing on
/// this grid made taken from `memo`.
#[allow(clippy::too_many_arguments)]
pub fn smooth_spliced_shared(
    grid: &RiskGrid,
    old: &Trajectory,
    old_points: &[Point],
    from_s_m: f64,
    points: &[Point],
    opts: &SmoothOptions,
    tuning: &SmoothTuning,
    memo: Option<&RepairMemo>,
) -> Result<(Trajectory, Option<SpliceReport>), SmoothError> {
    let memo = memo.filter(|m| m.is_for(grid));
    match splice(grid, old, old_points, from_s_m, points, opts, tuning, memo) {
        Some(r) => Ok((r.0, Some(r.1))),
        None => smooth_path_shared(grid, points, opts, tuning, memo).map(|t| (t, None)),
    }
}

/// The splice of [`smooth_spliced`], or `None` when it does not apply.
#[allow(clippy::too_many_arguments)]
fn splice(
    grid: &RiskGrid,
    old: &Trajectory,
    old_points: &[Point],
    from_s_m: f64,
    points: &[Point],
    opts: &SmoothOptions,
    tuning: &SmoothTuning,
    memo: Option<&RepairMemo>,
) -> Option<(Trajectory, SpliceReport)> {
    let n = points.len();
    if old.cut_corners > 0 || old.segments.is_empty() || n < 2 || !from_s_m.is_finite() {
        return None;
    }
    opts.validate().ok()?;
    tuning.validate(opts).ok()?;
    let is_old_vertex = |p: Point| old_points.contains(&p);
    let w = &old.waypoints;
    let nl = old.segments.len();

    // The leg the UAV is on and how far along it (the same walk as `pose_at`).
    let (k0, u) = {
        let mut rest = from_s_m.max(0.0);
        let mut at = None;
        for (k, seg) in old.segments.iter().enumerate() {
            let l = seg.length();
            if rest <= l {
                at = Some((k, rest));
                break;
            }
            rest -= l;
        }
        at?
    };
    let tail = tail_of(&old.segments[k0], u);
    if tail.length() < 1e-6 || tail.start.point() != points[0] {
        return None;
    }

    // Prefix: the old waypoints after the UAV's leg, matched against points[1..] while both
    // agree; an old waypoint that is no vertex of the old polyline was inserted by the
    // smoother and lies on its segment.
    // (waypoint of the old curve, vertex)
    let mut pre: Vec<(usize, usize)> = Vec::with_capacity(n.min(nl + 1));
    pre.push((k0, 0));
    {
        let mut q = 1;
        for (k, wp) in w.iter().enumerate().take(nl + 1).skip(k0 + 1) {
            if q >= n {
                break;
            }
            let p = wp.point();
            if p == points[q] {
                pre.push((k, q));
                q += 1;
            } else if is_old_vertex(p) {
                break;
            }
        }
    }
    // Suffix: the same from the goal backwards.
    let mut suf: Vec<(usize, usize)> = Vec::with_capacity(n.min(nl + 1));
    {
        let mut q = n;
        for k in (k0 + 1..=nl).rev() {
            if q == 0 {
                break;
            }
            let p = w[k].point();
            if p == points[q - 1] {
                suf.push((k, q - 1));
                q -= 1;
            } else if is_old_vertex(p) {
                break;
            }
        }
    }
    if suf.first().map(|&(k, _)| k) != Some(nl) {
        suf.clear(); // the old curve does not end at this path's end
    }
    // The changed part lies strictly between the matched runs: vertex indices of points
    // covered by both runs cannot be told apart (a path that did not change).
    let a = pre.last().map_or(0, |&(_, q)| q + 1);
    let b = suf.last().map_or(n, |&(_, q)| q);
    if b < a {
        return None;
    }
    // Kept prefix up to vertex `qi` (old waypoint `wi`), kept suffix from vertex `qj`
    // (old waypoint `wj`); the margin keeps them off the change.
    let (wi, qi) = pre
        .iter()
        .rev()
        .find(|&&(_, q)| q + SPLICE_MARGIN < a && q > 0)
        .copied()
        .unwrap_or((k0, 0));
    let (wj, qj) = suf
        .iter()
        .rev()
        .find(|&&(_, q)| q >= b + SPLICE_MARGIN && q < n - 1)
        .copied()
        .unwrap_or((nl, n - 1));
    let keep_pre = qi > 0;
    let keep_suf = qj < n - 1;
    if (!keep_pre && !keep_suf) || qi >= qj || (keep_pre && keep_suf && wi >= wj) {
        return None;
    }

    // The stretch, from and to the old curve's poses at its ends.
    let stretch_tuning = SmoothTuning {
        start_heading_rad: if keep_pre {
            Some(w[wi].heading_rad)
        } else {
            tuning.start_heading_rad
        },
        goal_heading_rad: if keep_suf {
            Some(w[wj].heading_rad)
        } else {
            tuning.goal_heading_rad
        },
        ..*tuning
    };
    let stretch_start = if keep_pre { w[wi].point() } else { points[0] };
    let mut stretch_pts = Vec::with_capacity(qj - qi + 1);
    stretch_pts.push(stretch_start);
    stretch_pts.extend_from_slice(&points[qi + 1..=qj]);
    // Its deviation is measured below, with the whole curve's.
    let (mid, mid_orig) = smooth_legs_with(
        grid,
        &stretch_pts,
        opts,
        &stretch_tuning,
        Deviation::Skip,
        memo,
        (!keep_pre, !keep_suf),
    )
    .ok()?;
    if mid.segments.is_empty() {
        return None;
    }

    // Kept legs, checked on the new map: (leg, input segment of `points` it lies on).
    let mut kept_pre: Vec<(DubinsPath, usize)> =
        Vec::with_capacity(if keep_pre { wi - k0 } else { 0 });
    let mut kept_suf: Vec<(DubinsPath, usize)> = Vec::with_capacity(nl.saturating_sub(wj));
    if keep_pre {
        kept_pre.push((tail, 0));
        let mut q = 0;
        for k in k0 + 1..wi {
            if let Some(&(_, qk)) = pre.iter().find(|&&(wk, _)| wk == k) {
                q = qk;
            }
            kept_pre.push((old.segments[k], q));
        }
    }
    if keep_suf {
        let mut q = qj;
        for k in wj..nl {
            if let Some(&(_, qk)) = suf.iter().find(|&&(wk, _)| wk == k) {
                q = qk;
            }
            kept_suf.push((old.segments[k], q));
        }
    }
    let cap = tuning.deviation_cap_m(opts);
    let mut cost = mid.cost;
    let mut over_cap_legs = mid.over_cap_legs;
    // The kept legs at the curve's ends owe what its end points allow, as in the smoother.
    let ends = EndRoom::new(
        grid,
        Some(points[0]),
        Some(points[n - 1]),
        tuning.clearance_m,
    );
    let (n_pre, n_suf) = (kept_pre.len(), kept_suf.len());
    for (i, (leg, _)) in kept_pre.iter().chain(&kept_suf).enumerate() {
        // The prefix starts with the UAV's leg (from `points[0]`); the suffix ends at the goal.
        let c = ends.owed(
            grid,
            tuning.clearance_m,
            leg,
            i == 0 && n_pre > 0,
            i + 1 == n_pre + n_suf && n_suf > 0,
        );
        cost += shared_leg_check(memo, grid, leg, c).ok()?;
        let end = leg.endpoint().point();
        if shared_leg_deviation(memo, leg, leg.start.point(), end) > cap {
            over_cap_legs += 1;
        }
    }
    // Kept waypoints that are no vertex of `points` were inserted by the old smoothing.
    let kept_inserted = kept_pre
        .iter()
        .skip(1)
        .chain(kept_suf.iter().skip(1))
        .filter(|(leg, _)| !points.contains(&leg.start.point()))
        .count();

    let mut segments = Vec::with_capacity(kept_pre.len() + mid.segments.len() + kept_suf.len());
    let mut orig_of = Vec::with_capacity(segments.capacity());
    for (leg, q) in &kept_pre {
        segments.push(*leg);
        orig_of.push(*q);
    }
    for (leg, q) in mid.segments.iter().zip(&mid_orig) {
        segments.push(*leg);
        orig_of.push(q + qi);
    }
    for (leg, q) in &kept_suf {
        segments.push(*leg);
        orig_of.push(*q);
    }
    let mut waypoints: Vec<Pose> = segments.iter().map(|l| l.start).collect();
    waypoints.push(if keep_suf {
        w[nl]
    } else {
        mid.waypoints[mid.waypoints.len() - 1]
    });
    let min_radius_used_m = segments.iter().map(|l| l.radius_m).fold(f64::MAX, f64::min);
    let step = deviation_step(grid, min_radius_used_m);
    let max_deviation_m = deviation_to_polyline(points, &segments, &orig_of, step);
    let report = SpliceReport {
        kept_before: kept_pre.len(),
        smoothed_legs: mid.segments.len(),
        kept_after: kept_suf.len(),
    };
    Some((
        Trajectory {
            length_m: segments.iter().map(DubinsPath::length).sum(),
            segments,
            waypoints,
            max_deviation_m,
            deviation_step_m: step,
            cost,
            inserted_waypoints: mid.inserted_waypoints + kept_inserted,
            cut_corners: mid.cut_corners,
            over_cap_legs,
            min_radius_used_m,
            flight_check: FlightCheck::default(),
        },
        report,
    ))
}

/// The rest of `leg` after its first `s_m` metres: the same curve from the pose there.
fn tail_of(leg: &DubinsPath, s_m: f64) -> DubinsPath {
    let mut rest = s_m.clamp(0.0, leg.length());
    let mut lengths = leg.lengths_m;
    for l in &mut lengths {
        let d = rest.min(*l);
        *l -= d;
        rest -= d;
    }
    DubinsPath {
        start: leg.sample(s_m),
        radius_m: leg.radius_m,
        word: leg.word,
        lengths_m: lengths,
    }
}

/// Samples of a leg evaluated first in [`deviation_to_polyline`]: every `COARSE`-th one.
const COARSE: usize = 4;

/// Largest distance from the curve to the polyline, sampled every `step` metres. Each sample
/// is first measured against the polyline segments next to its own leg. Only when that
/// distance beats the running maximum is the whole polyline searched (a nearer segment
/// elsewhere can only lower the distance). Distances are compared squared.
///
/// The distance to the polyline changes by at most the arc length between two samples, so
/// every `COARSE`-th sample of a leg is measured first, and the samples between two of them
/// only when that bound lets them beat the maximum; and a whole leg is skipped when an exact
/// bound of its distance to its local segments is below the maximum. The result is the
/// maximum over all the samples, as if each had been measured.
fn deviation_to_polyline(
    points: &[Point],
    segments: &[DubinsPath],
    orig_of: &[usize],
    step: f64,
) -> f64 {
    let nseg = points.len().saturating_sub(1);
    let dist2_range = |p: Point, lo: usize, hi: usize| {
        (lo..hi.min(nseg))
            .map(|k| {
                let q = geom::closest_on_segment(points[k], points[k + 1], p);
                let (dx, dy) = (q.x_m - p.x_m, q.y_m - p.y_m);
                dx * dx + dy * dy
            })
            .fold(f64::INFINITY, f64::min)
    };
    let mut max2 = 0.0_f64;
    // Measures one sample and returns an upper bound of its distance.
    let visit = |max2: &mut f64, p: Point, o: usize| {
        let near = dist2_range(p, o.saturating_sub(1), o + 2);
        if near > *max2 {
            *max2 = max2.max(dist2_range(p, 0, nseg));
        }
        near.sqrt()
    };
    // An upper bound of every sample's distance on each leg: per piece (arc or straight), the
    // exact largest distance to the nearest of its local polyline segments. Legs are scanned
    // from the largest bound down, and a leg whose bound is below the maximum found so far
    // cannot raise it: its samples are not computed. A looser bound that needs no search over
    // angles (`geom::max_dist_to_segment_bound`) orders the legs; the exact one is only
    // computed for a leg the loose one cannot skip.
    let local_bound = |seg: &DubinsPath, o: usize| {
        leg_bound(points, seg, o, |piece| {
            let piece = *piece;
            move |a, b| geom::max_dist_to_segment(&piece, a, b)
        })
    };
    let loose_bound = |seg: &DubinsPath, o: usize| {
        leg_bound(points, seg, o, |piece| {
            let hull = geom::Hull::of(piece);
            move |a, b| geom::max_dist_to_segment_bound(&hull, a, b)
        })
    };
    // The margin covers the rounding between a bound and the sampled points.
    let below_max = |bound: f64, max2: f64| bound + 1e-9 * (1.0 + bound) < max2.sqrt();
    // Legs are taken best bound first, each bound refined only when the leg comes up: the
    // ellipse bound (`ellipse_bound`, no trigonometry past the leg's end point), then the loose
    // one, then the exact one. A leg whose current bound is below the maximum cannot raise
    // it, and neither can any leg after it.
    let mut legs: BinaryHeap<LegBound> = segments
        .iter()
        .zip(orig_of)
        .enumerate()
        .map(|(j, (seg, &o))| LegBound {
            bound: ellipse_bound(points, seg, o),
            stage: 0,
            j,
        })
        .collect();
    let mut coarse: Vec<(usize, f64, f64)> = Vec::new();
    while let Some(LegBound { bound, stage, j }) = legs.pop() {
        if below_max(bound, max2) {
            break; // and so is every leg after it
        }
        let (seg, o) = (&segments[j], orig_of[j]);
        if stage == 0 {
            let loose = loose_bound(seg, o);
            // A bound at least as tight as both: when the loose one is the looser, the leg
            // keeps its place.
            legs.push(LegBound {
                bound: loose.min(bound),
                stage: 1,
                j,
            });
            continue;
        }
        if below_max(local_bound(seg, o), max2) {
            continue;
        }
        // The arc lengths of `sample_many`: every `step` before the end, then the end.
        let len = seg.length();
        let step = if step.is_finite() && step > 0.0 {
            step.max(len * 1e-7)
        } else {
            len.max(f64::MIN_POSITIVE)
        };
        let n = (len / step).floor() as usize;
        let m = (0..=n).filter(|&i| (i as f64 * step) < len).count();
        let at = |i: usize| if i < m { i as f64 * step } else { len };
        let sampler = crate::dubins::Sampler::new(seg);
        let point = |i: usize| {
            if i < m {
                sampler.sample(at(i)).point()
            } else {
                seg.endpoint().point()
            }
        };
        // Samples 0..=m (m is the end): the coarse ones first, with their bounds.
        coarse.clear();
        let mut i = 0;
        loop {
            coarse.push((i, at(i), visit(&mut max2, point(i), o)));
            if i == m {
                break;
            }
            i = (i + COARSE).min(m);
        }
        for w in coarse.windows(2) {
            let ((i0, s0, b0), (i1, s1, b1)) = (w[0], w[1]);
            if i1 == i0 + 1 {
                continue;
            }
            // Between the two, the distance is below the tent of their bounds.
            let bound = 0.5 * (b0 + b1 + (s1 - s0));
            if bound + 1e-9 <= max2.sqrt() {
                continue;
            }
            for j in i0 + 1..i1 {
                visit(&mut max2, point(j), o);
            }
        }
    }
    max2.sqrt()
}

/// A leg in [`deviation_to_polyline`]'s queue: its best bound so far (0: the ellipse bound,
/// 1: the loose one too). Larger bounds first, then lower leg indices (a leg is in the queue
/// once at a time).
#[derive(Debug, Clone, Copy)]
struct LegBound {
    bound: f64,
    stage: u8,
    j: usize,
}

impl PartialEq for LegBound {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == std::cmp::Ordering::Equal
    }
}

impl Eq for LegBound {}

impl PartialOrd for LegBound {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}

impl Ord for LegBound {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.bound.total_cmp(&o.bound).then(o.j.cmp(&self.j))
    }
}

/// A bound of the distance from every point of leg `seg` (smoothed from input segment `o`)
/// to the polyline `points` from the leg's two ends and its length alone. Every point `p` of
/// a curve of length `L` from `A` to `B` has `|pA| + |pB| <= L`: it lies in the ellipse with
/// foci `A` and `B` and major axis `L`, whose points are at most its semi-minor axis
/// `sqrt(L^2 - |AB|^2) / 2` from the chord `AB`. The chord in turn lies within the larger of
/// its ends' distances of a local segment (the distance to a segment is convex along the
/// chord). So the bound is that semi-minor axis plus, over the local segments, the smallest
/// of the larger end distance. Most legs run along their own input segment, whose ends lie on
/// it: for a straight leg the bound is about 0, for a gentle one a fraction of its length.
fn ellipse_bound(points: &[Point], seg: &DubinsPath, o: usize) -> f64 {
    let nseg = points.len().saturating_sub(1);
    let (lo, hi) = (o.saturating_sub(1), (o + 2).min(nseg));
    if lo >= hi {
        return f64::INFINITY;
    }
    let (a, b) = (seg.start.point(), seg.endpoint().point());
    let len = seg.length();
    let d = a.dist(b);
    // `L - |AB|` is tiny on a straight leg, and the computed end point is off by rounding in
    // proportion to the coordinates' size, not the leg's: `slack` widens it by far more than
    // that rounding, so the ellipse still holds the leg on a map tens of kilometres across.
    let slack = 1e-12 * (a.x_m.abs() + a.y_m.abs() + len);
    let semi_minor =
        0.5 * ((len - d + slack).max(0.0) * (len + d + slack)).sqrt() + 1e-9 * (1.0 + len);
    let ends = (lo..hi)
        .map(|k| {
            geom::dist_to_segment(points[k], points[k + 1], a).max(geom::dist_to_segment(
                points[k],
                points[k + 1],
                b,
            ))
        })
        .fold(f64::INFINITY, f64::min);
    semi_minor + ends
}

/// A bound of the distance from every point of leg `seg` (smoothed from input segment `o`)
/// to the polyline `points`: per piece, the smallest of `per_piece(piece)(a, b)` over the
/// leg's local segments `a -> b` (the one it was smoothed from and its neighbours); the
/// largest over the pieces. Infinite when the leg has no local segment.
fn leg_bound<G: Fn(Point, Point) -> f64>(
    points: &[Point],
    seg: &DubinsPath,
    o: usize,
    per_piece: impl Fn(&geom::Piece) -> G,
) -> f64 {
    let nseg = points.len().saturating_sub(1);
    let (lo, hi) = (o.saturating_sub(1), (o + 2).min(nseg));
    if lo >= hi {
        return f64::INFINITY;
    }
    geom::pieces(seg)
        .iter()
        .map(|piece| {
            let to = per_piece(piece);
            (lo..hi)
                .map(|k| to(points[k], points[k + 1]))
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    /// The deviation of every sample against the whole polyline, the plain way.
    fn deviation_every_sample(points: &[Point], segments: &[DubinsPath], step: f64) -> f64 {
        segments
            .iter()
            .flat_map(|s| s.sample_many(step))
            .map(|pose| {
                points
                    .windows(2)
                    .map(|w| geom::dist_to_segment(w[0], w[1], pose.point()))
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max)
    }

    /// Every chord between samples walked, the plain way.
    fn as_flown_every_chord(t: &Trajectory, grid: &RiskGrid, step: f64) -> bool {
        let pts: Vec<Point> = t.sample(step).iter().map(|q| q.point()).collect();
        !pts.is_empty()
            && pts.windows(2).all(|w| {
                // The walk itself, not the clearance field's shortcut.
                crate::los::for_each_touched_cell(grid, w[0], w[1], |c| !grid.is_no_fly(c))
            })
    }

    /// Asserts that `is_clear_as_flown` answers as walking every chord and `is_clear_both`
    /// as the two checks together; returns the as-flown answer.
    fn as_flown_checks_agree(t: &Trajectory, g: &RiskGrid, step: f64) -> bool {
        let fast = t.is_clear_as_flown(g, step);
        assert_eq!(fast, as_flown_every_chord(t, g, step), "step {step}");
        let both = t.is_clear(g) && fast;
        assert_eq!(t.is_clear_both(g, step), both, "step {step}");
        fast
    }

    /// Random grids with no-fly cells (from none to dense) and random legs: the field's
    /// shortcut in `leg_is_clear` and `square_is_flyable` gives the walk's and the scan's
    /// answers, and is taken often.
    #[test]
    fn the_clearance_field_shortcuts_give_the_walks_answers() {
        let mut rng = SplitMix64::new(41);
        let (mut shortcut, mut clear, mut blocked) = (0, 0, 0);
        let (mut sq_true, mut sq_false) = (0, 0);
        for round in 0..400 {
            let (w, h, cs) = (50u32, 40u32, 5.0);
            let p = [0.0, 0.002, 0.01, 0.05][round % 4];
            let grid = crate::grid::scattered_no_fly_grid(&mut rng, (w, h, cs), p, |_| 0.3);
            let field = grid.clearance_field();
            let pose = |rng: &mut SplitMix64| {
                Pose::new(
                    rng.range_f64(-5.0, 255.0),
                    rng.range_f64(-5.0, 205.0),
                    rng.range_f64(-3.2, 3.2),
                )
            };
            // Legs across the map and short ones, which the field can pass whole.
            let q0 = pose(&mut rng);
            let q1 = if round % 3 == 0 {
                pose(&mut rng)
            } else {
                Pose::new(
                    q0.x_m + rng.range_f64(-25.0, 25.0),
                    q0.y_m + rng.range_f64(-25.0, 25.0),
                    rng.range_f64(-3.2, 3.2),
                )
            };
            let Ok(leg) = DubinsPath::shortest(q0, q1, rng.range_f64(2.0, 20.0)) else {
                continue;
            };
            for c in [0.0, 0.4, 2.0, 6.0] {
                let want = leg_check(&grid, &leg, c).is_ok();
                assert_eq!(leg_is_clear(&grid, field, &leg, c), want, "{leg:?} c {c}");
                let taken = geom::pieces(&leg).iter().all(|pc| {
                    let half = 0.5 * pc.len;
                    grid.clear_within(field, pc.pose_at(half).point(), half + c)
                });
                shortcut += taken as usize;
                if want {
                    clear += 1;
                } else {
                    blocked += 1;
                }
            }
            for _ in 0..20 {
                let pt = Point::new(rng.range_f64(-3.0, 253.0), rng.range_f64(-3.0, 203.0));
                let r = rng.range_f64(0.0, 30.0);
                let want = square_scan(&grid, pt, r);
                assert_eq!(square_is_flyable(&grid, field, pt, r), want, "{pt:?} r {r}");
                if want {
                    sq_true += 1;
                } else {
                    sq_false += 1;
                }
            }
        }
        assert!(
            shortcut > 100 && clear > 300 && blocked > 300,
            "{shortcut} by the field, {clear} clear, {blocked} blocked"
        );
        assert!(sq_true > 500 && sq_false > 500, "{sq_true} / {sq_false}");
    }

    #[test]
    fn the_as_flown_check_with_block_shortcuts_equals_walking_every_chord() {
        let mut rng = SplitMix64::new(23);
        let (mut clear, mut blocked, mut tried) = (0, 0, 0);
        while tried < 300 {
            let grid = RiskGrid::uniform(60, 60, 5.0, 0.2).unwrap();
            let n = 3 + rng.below(6) as usize;
            let points: Vec<Point> = (0..n)
                .map(|_| Point::new(rng.range_f64(4.0, 296.0), rng.range_f64(4.0, 296.0)))
                .collect();
            let r = rng.range_f64(2.0, 30.0);
            let tuning = SmoothTuning {
                max_deviation_m: Some(f64::MAX),
                ..SmoothTuning::default()
            };
            let Ok(t) = smooth_path_with(&grid, &points, &SmoothOptions::new(r, r), &tuning) else {
                continue;
            };
            tried += 1;
            // No-fly cells next to the curve (some under it, most beside it) and at the edge.
            let mut g = grid.clone();
            let samples = t.sample(1.0);
            for _ in 0..rng.below(12) {
                let q = samples[rng.below(samples.len() as u64) as usize].point();
                let off = Point::new(
                    q.x_m + rng.range_f64(-8.0, 8.0),
                    q.y_m + rng.range_f64(-8.0, 8.0),
                );
                if let Some(c) = g.cell_at(off) {
                    g.set(c, 1.0).unwrap();
                }
            }
            for step in [FLIGHT_SAMPLE_STEP_M, 0.05, 2.4, 2.6, 7.0] {
                if as_flown_checks_agree(&t, &g, step) {
                    clear += 1;
                } else {
                    blocked += 1;
                }
            }
        }
        assert!(
            clear > 100 && blocked > 100,
            "{clear} clear, {blocked} blocked"
        );
    }

    /// A quarter circle of radius 20 m whose inner side passes a no-fly cell's corner at
    /// `f` times the sagitta of one 0.5 m step, right where a chord's middle lies: the curve
    /// is clear, the chord cuts the corner when `f < 1`, and `is_clear_both` must see it
    /// (its band may not be narrower than the sagitta).
    #[test]
    fn is_clear_both_catches_a_chord_cutting_a_corner_the_curve_misses() {
        let (r, step): (f64, f64) = (20.0, 0.5);
        let sag = r * (1.0 - (0.5 * step / r).cos());
        let corner = Point::new(110.0, 60.0);
        // Chord 10 runs from 5 m to 5.5 m of the arc; its middle is at 5.25 m.
        let alpha = 5.25 / r;
        for (f, chords_clear) in [(0.85, false), (0.5, false), (1.5, true), (3.0, true)] {
            let d = r - f * sag;
            let c = Point::new(corner.x_m - d * alpha.sin(), corner.y_m + d * alpha.cos());
            let start = Pose::new(c.x_m, c.y_m - r, 0.0);
            let end = Pose::new(c.x_m + r, c.y_m, FRAC_PI_2);
            let leg = DubinsPath::shortest(start, end, r).unwrap();
            assert!((leg.length() - r * FRAC_PI_2).abs() < 1e-9, "{leg:?}");
            let t = Trajectory {
                length_m: leg.length(),
                waypoints: vec![start, end],
                segments: vec![leg],
                max_deviation_m: 0.0,
                deviation_step_m: 0.1,
                cost: 0.0,
                inserted_waypoints: 0,
                cut_corners: 0,
                over_cap_legs: 0,
                min_radius_used_m: r,
                flight_check: FlightCheck::default(),
            };
            let mut g = RiskGrid::uniform(40, 40, 5.0, 0.2).unwrap();
            // The cell up and to the left of the corner, on the circle's inner side.
            g.set(g.cell_at(Point::new(107.5, 62.5)).unwrap(), 1.0)
                .unwrap();
            assert!(t.is_clear(&g), "f {f}");
            assert_eq!(as_flown_every_chord(&t, &g, step), chords_clear, "f {f}");
            assert_eq!(t.is_clear_as_flown(&g, step), chords_clear, "f {f}");
            assert_eq!(t.is_clear_both(&g, step), chords_clear, "f {f}");
        }
    }

    /// Curves over scattered no-fly cells, many of them passing one closely: the as-flown
    /// check (its clear pieces passed by the clearance field) answers as walking every chord
    /// does, and `is_clear_both` (its sagitta band) as the two checks do.
    #[test]
    fn the_as_flown_check_over_scattered_cells_equals_walking_every_chord() {
        let mut rng = SplitMix64::new(29);
        let (mut clear, mut blocked, mut tried) = (0, 0, 0);
        let tuning = SmoothTuning {
            max_deviation_m: Some(f64::MAX),
            ..SmoothTuning::default()
        };
        while tried < 400 {
            let grid = RiskGrid::uniform(60, 60, 5.0, 0.2).unwrap();
            let n = 3 + rng.below(5) as usize;
            let points: Vec<Point> = (0..n)
                .map(|_| Point::new(rng.range_f64(4.0, 296.0), rng.range_f64(4.0, 296.0)))
                .collect();
            let r = rng.range_f64(3.0, 25.0);
            let Ok(t) = smooth_path_with(&grid, &points, &SmoothOptions::new(r, r), &tuning) else {
                continue;
            };
            tried += 1;
            // Single no-fly cells strewn over the map, 0.5 % to 3 % of them.
            let mut g = grid.clone();
            let density = rng.range_f64(0.005, 0.03);
            for y in 0..60 {
                for x in 0..60 {
                    if rng.range_f64(0.0, 1.0) < density {
                        g.set(Cell::new(x, y), 1.0).unwrap();
                    }
                }
            }
            for step in [FLIGHT_SAMPLE_STEP_M, 0.2, 1.3] {
                if as_flown_checks_agree(&t, &g, step) {
                    clear += 1;
                } else {
                    blocked += 1;
                }
            }
        }
        assert!(
            clear > 150 && blocked > 150,
            "{clear} clear, {blocked} blocked"
        );
    }

    #[test]
    fn the_chord_bound_leaves_every_curve_as_solving_every_edge() {
        let mut rng = SplitMix64::new(31);
        let (mut tried, mut repaired) = (0, 0);
        while tried < 300 {
            let mut grid = RiskGrid::uniform(80, 80, 5.0, 0.2).unwrap();
            for _ in 0..rng.below(40) {
                let c = Cell::new(rng.below(80) as u32, rng.below(80) as u32);
                grid.set(c, 1.0).unwrap();
            }
            let n = 3 + rng.below(8) as usize;
            let points: Vec<Point> = (0..n)
                .map(|_| Point::new(rng.range_f64(10.0, 390.0), rng.range_f64(10.0, 390.0)))
                .collect();
            if !points
                .windows(2)
                .all(|w| crate::los::segment_is_clear(&grid, w[0], w[1]))
            {
                continue;
            }
            let r = rng.range_f64(2.0, 40.0);
            let opts = SmoothOptions::new(r, r / 4.0);
            let tuning = SmoothTuning::default();
            let bounded = smooth_legs(&grid, &points, &opts, &tuning);
            SOLVE_EVERY_EDGE.with(|c| c.set(true));
            let every = smooth_legs(&grid, &points, &opts, &tuning);
            SOLVE_EVERY_EDGE.with(|c| c.set(false));
            match (&bounded, &every) {
                (Ok((a, oa)), Ok((b, ob))) => {
                    assert_eq!(format!("{a:?}"), format!("{b:?}"));
                    assert_eq!(oa, ob);
                    if a.min_radius_used_m < r || a.inserted_waypoints > 0 {
                        repaired += 1;
                    }
                }
                (Err(a), Err(b)) => assert_eq!(format!("{a:?}"), format!("{b:?}")),
                _ => panic!("{bounded:?} vs {every:?}"),
            }
            tried += 1;
        }
        assert!(repaired > 10, "only {repaired} curves needed a repair");
    }

    /// Every cell that a point of a leg, or of its parallels at the margin, lies in (closed
    /// cells: the neighbours across a boundary it is on too) is within the box test's reach;
    /// and a box well beyond the leg's length is not.
    #[test]
    fn a_leg_reaches_every_box_holding_a_cell_it_touches() {
        let grid = RiskGrid::uniform(60, 60, 5.0, 0.2).unwrap();
        let mut rng = SplitMix64::new(91);
        let mut far = 0;
        for _ in 0..400 {
            let pose = |rng: &mut SplitMix64| {
                Pose::new(
                    rng.range_f64(60.0, 240.0),
                    rng.range_f64(60.0, 240.0),
                    rng.range_f64(-3.2, 3.2),
                )
            };
            let (a, b) = (pose(&mut rng), pose(&mut rng));
            let Ok(leg) = DubinsPath::shortest(a, b, rng.range_f64(2.0, 30.0)) else {
                continue;
            };
            let margin = rng.range_f64(0.0, 2.0);
            let len = leg.length();
            for i in 0..=200 {
                let q = leg.sample(len * f64::from(i) / 200.0);
                let (sn, cs) = q.heading_rad.sin_cos();
                for d in [-margin, 0.0, margin] {
                    let p = Point::new(q.x_m - d * sn, q.y_m + d * cs);
                    let Some(c) = grid.cell_at(p) else { continue };
                    let bb = (
                        c.x.saturating_sub(1),
                        c.y.saturating_sub(1),
                        c.x + 1,
                        c.y + 1,
                    );
                    assert!(leg_may_reach_box(&grid, &leg, margin, bb), "{leg:?} {p:?}");
                }
            }
            let c = grid.cell_at(leg.start.point()).unwrap();
            let r = ((len + margin) / 5.0) as u32 + 3;
            if c.x + r < 60 {
                far += 1;
                let bb = (c.x + r, 0, 59, 59);
                assert!(!leg_may_reach_box(&grid, &leg, margin, bb), "{leg:?}");
            }
        }
        assert!(far > 20, "{far}");
    }

    #[test]
    fn the_ellipse_bound_holds_at_every_point_of_a_leg() {
        // Legs between points on or near the middle segment of a random polyline, with any
        // headings (loops included): every sample lies within the bound of a local segment.
        let mut rng = SplitMix64::new(23);
        let (mut legs, mut small) = (0, 0);
        while legs < 2000 {
            // Near the origin, or 20 km from it (rounding grows with the coordinates).
            let far = if legs % 2 == 0 { 0.0 } else { 20_000.0 };
            let points: Vec<Point> = (0..4)
                .map(|_| {
                    Point::new(
                        far + rng.range_f64(0.0, 200.0),
                        far + rng.range_f64(0.0, 200.0),
                    )
                })
                .collect();
            let near = |rng: &mut SplitMix64, off: f64| {
                let q = points[1].lerp(points[2], rng.range_f64(0.0, 1.0));
                Point::new(
                    q.x_m + rng.range_f64(-off, off),
                    q.y_m + rng.range_f64(-off, off),
                )
            };
            let off = [0.0, 0.5, 5.0][rng.below(3) as usize];
            let (a, b) = (near(&mut rng, off), near(&mut rng, off));
            let along = (b.y_m - a.y_m).atan2(b.x_m - a.x_m);
            let heading = |rng: &mut SplitMix64| match rng.below(3) {
                0 => along,
                1 => along + rng.range_f64(-0.3, 0.3),
                _ => rng.range_f64(-std::f64::consts::PI, std::f64::consts::PI),
            };
            let (h0, h1) = (heading(&mut rng), heading(&mut rng));
            let r = rng.range_f64(2.0, 30.0);
            let Ok(leg) = DubinsPath::shortest(Pose::at(a, h0), Pose::at(b, h1), r) else {
                continue;
            };
            legs += 1;
            let bound = ellipse_bound(&points, &leg, 1);
            let worst = leg
                .sample_many(0.05)
                .iter()
                .map(|q| {
                    points
                        .windows(2)
                        .map(|w| geom::dist_to_segment(w[0], w[1], q.point()))
                        .fold(f64::INFINITY, f64::min)
                })
                .fold(0.0, f64::max);
            assert!(worst <= bound, "{worst} > {bound}: {leg:?} {points:?}");
            small += usize::from(bound < 0.25 * leg.length());
        }
        // Not vacuous: it is far below the trivial half length for many of them.
        assert!(small > 300, "{small}");
    }

    #[test]
    fn the_bounded_deviation_scan_finds_the_maximum_of_every_sample() {
        let grid = RiskGrid::uniform(200, 200, 5.0, 0.2).unwrap();
        let mut rng = SplitMix64::new(11);
        let mut tried = 0;
        while tried < 300 {
            let n = 3 + rng.below(8) as usize;
            let points: Vec<Point> = (0..n)
                .map(|_| Point::new(rng.range_f64(50.0, 950.0), rng.range_f64(50.0, 950.0)))
                .collect();
            let r = rng.range_f64(2.0, 40.0);
            let tuning = SmoothTuning {
                max_deviation_m: Some(f64::MAX),
                ..SmoothTuning::default()
            };
            let Ok((t, orig_of)) = smooth_legs(&grid, &points, &SmoothOptions::new(r, r), &tuning)
            else {
                continue;
            };
            tried += 1;
            for step in [t.deviation_step_m, 0.3, 2.0] {
                let fast = deviation_to_polyline(&points, &t.segments, &orig_of, step);
                let every = deviation_every_sample(&points, &t.segments, step);
                assert!(
                    (fast - every).abs() <= 1e-9,
                    "{fast} vs {every} (step {step})"
                );
            }
        }
    }

    /// The default tuning with a clearance of 1 m, the flight clearance on 5 m cells.
    fn one_metre() -> SmoothTuning {
        SmoothTuning {
            clearance_m: 1.0,
            ..SmoothTuning::default()
        }
    }

    /// A wall of no-fly cells with its top edge at y = 20 m (row 6 of a 20 x 10 map of 5 m
    /// cells, columns 2-17), flyable elsewhere.
    fn walled_grid() -> RiskGrid {
        let mut g = RiskGrid::uniform(20, 10, 5.0, 0.5).unwrap();
        for x in 2..18 {
            g.set(Cell::new(x, 6), 1.0).unwrap();
        }
        g
    }

    /// A goal 2 cm above the wall, reached after a sharp turn: with the flight clearance of
    /// 1 m owed by every leg no curve ends there (the point itself has 2 cm of room), and the
    /// mission flew its polyline. The last leg now owes half the goal's room; the others still
    /// owe the whole clearance, and the curve touches no no-fly cell.
    #[test]
    fn a_goal_beside_a_no_fly_cell_gets_a_curve() {
        let g = walled_grid();
        let goal = Point::new(40.0, 20.02);
        let points = [Point::new(2.5, 27.5), Point::new(42.5, 27.5), goal];
        let tuning = one_metre();
        let owed = end_clearance_m(&g, goal, 1.0);
        assert!((owed - 0.01).abs() < 1e-9, "{owed}");
        let t = smooth_path_with(&g, &points, &SmoothOptions::new(10.0, 2.5), &tuning)
            .expect("a curve to the goal beside the wall");
        assert!(t.is_clear(&g));
        assert!(t.keeps_room(&g, 1.0));
        // The clearance is given up on the last leg only, and only there.
        assert!(!t.keeps_clearance(&g, 1.0));
        let field = g.clearance_field();
        let n = t.segments.len();
        for (i, leg) in t.segments.iter().enumerate() {
            assert_eq!(
                leg_is_clear(&g, field, leg, 1.0),
                i + 1 < n,
                "leg {i} of {n}"
            );
        }
        assert!(leg_is_clear(&g, field, &t.segments[n - 1], owed));
        // The same goal raised by 2 m has its room, and every leg owes the whole clearance.
        let high = Point::new(40.0, 22.02);
        assert_eq!(end_clearance_m(&g, high, 1.0), 1.0);
        let t = smooth_path_with(
            &g,
            &[points[0], points[1], high],
            &SmoothOptions::new(10.0, 2.5),
            &tuning,
        )
        .unwrap();
        assert!(t.keeps_clearance(&g, 1.0));
    }

    /// A goal beside a wall reached by a long segment at 45 degrees: only its last metre or
    /// two comes within the clearance of the wall. The allowance holds only for a short last
    /// leg, so the curve is not let off along the whole segment: the repair splits the long
    /// leg until its last part is short, and every other leg keeps the whole clearance.
    #[test]
    fn a_long_leg_to_a_cramped_goal_keeps_the_clearance_away_from_it() {
        let g = walled_grid();
        let goal = Point::new(85.0, 20.02);
        let points = [Point::new(30.0, 45.0), Point::new(60.0, 45.0), goal];
        let tuning = one_metre();
        // The long segment as one leg owes the whole clearance, and cannot keep it.
        let long = DubinsPath::shortest(
            Pose::at(points[1], direction(points[1], goal)),
            Pose::at(goal, direction(points[1], goal)),
            10.0,
        )
        .unwrap();
        assert!(!end_leg_is_short(&g, &long));
        let ends = EndRoom::new(&g, Some(points[1]), Some(goal), 1.0);
        assert_eq!(ends.for_leg(&g, 1.0, &long, 0, 1), 1.0);
        assert!(leg_check(&g, &long, 1.0).is_err());
        let t = smooth_path_with(&g, &points, &SmoothOptions::new(10.0, 2.5), &tuning)
            .expect("a curve to the goal beside the wall");
        assert!(t.is_clear(&g) && t.keeps_room(&g, 1.0));
        assert!(t.inserted_waypoints >= 1, "{t:?}");
        let field = g.clearance_field();
        let n = t.segments.len();
        assert!(end_leg_is_short(&g, &t.segments[n - 1]));
        // Within two turn radii of the goal.
        assert!(t.segments[n - 1].start.point().dist(goal) <= 20.0);
        for (i, leg) in t.segments.iter().enumerate().take(n - 1) {
            assert!(leg_is_clear(&g, field, leg, 1.0), "leg {i} of {n}");
        }
    }

    /// Random blocks of no-fly cells and polylines whose goal lies 0-0.9 m from one of them:
    /// every curve the smoother returns touches no no-fly cell, is clear as flown, keeps the
    /// whole clearance on every leg but a short end leg, and that leg keeps its end's
    /// allowance.
    #[test]
    fn curves_to_cramped_goals_stay_clear() {
        let mut rng = SplitMix64::new(59);
        let (mut cramped, mut tried) = (0, 0);
        while tried < 400 {
            let mut g = RiskGrid::uniform(30, 30, 5.0, 0.5).unwrap();
            for _ in 0..4 {
                let (x, y) = (rng.below(26) as u32 + 2, rng.below(26) as u32 + 2);
                for dx in 0..rng.below(3) as u32 + 1 {
                    for dy in 0..rng.below(3) as u32 + 1 {
                        g.set(Cell::new((x + dx).min(29), (y + dy).min(29)), 1.0)
                            .unwrap();
                    }
                }
            }
            // The goal just north of a no-fly cell whose northern neighbour is flyable.
            let c = Cell::new(rng.below(30) as u32, rng.below(29) as u32 + 1);
            let north = Cell::new(c.x, c.y - 1);
            if !g.is_no_fly(c) || g.is_no_fly(north) {
                continue;
            }
            let top = g.cell_center(c).y_m + 2.5;
            let goal = Point::new(
                g.cell_center(c).x_m + rng.range_f64(-2.4, 2.4),
                top + rng.range_f64(0.005, 0.9),
            );
            let start = Point::new(rng.range_f64(3.0, 147.0), rng.range_f64(3.0, 147.0));
            let mid = Point::new(rng.range_f64(3.0, 147.0), rng.range_f64(3.0, 147.0));
            let points = [start, mid, goal];
            if !points
                .windows(2)
                .all(|w| crate::los::segment_is_clear(&g, w[0], w[1]))
            {
                continue;
            }
            tried += 1;
            let Ok(t) = smooth_path_with(&g, &points, &SmoothOptions::new(10.0, 2.5), &one_metre())
            else {
                continue;
            };
            assert!(t.is_clear(&g), "case {tried}: {t:?}");
            assert!(
                t.is_clear_as_flown(&g, FLIGHT_SAMPLE_STEP_M),
                "case {tried}"
            );
            assert!(t.keeps_room(&g, 1.0), "case {tried}");
            let field = g.clearance_field();
            let n = t.segments.len();
            let (at_start, at_goal) = (
                end_clearance_m(&g, start, 1.0),
                end_clearance_m(&g, goal, 1.0),
            );
            for (i, leg) in t.segments.iter().enumerate() {
                let short = end_leg_is_short(&g, leg);
                let mut want: f64 = 1.0;
                if i == 0 && short {
                    want = want.min(at_start);
                }
                if i + 1 == n && short {
                    want = want.min(at_goal);
                }
                assert!(
                    leg_is_clear(&g, field, leg, want),
                    "case {tried}, leg {i} of {n}"
                );
                if !leg_is_clear(&g, field, leg, 1.0) {
                    cramped += 1;
                }
            }
        }
        // Curves that needed the allowance, and so could fail this test.
        assert!(cramped > 100, "{cramped} of {tried}");
    }

    /// `end_clearance_m` against the distance to every no-fly cell and the map's edge.
    #[test]
    fn end_clearance_is_half_the_room_of_a_cramped_end() {
        let mut rng = SplitMix64::new(41);
        for _ in 0..200 {
            let mut g = RiskGrid::uniform(12, 12, 5.0, 0.5).unwrap();
            for _ in 0..rng.below(20) {
                g.set(Cell::new(rng.below(12) as u32, rng.below(12) as u32), 1.0)
                    .unwrap();
            }
            for _ in 0..20 {
                let p = Point::new(rng.range_f64(0.0, 60.0), rng.range_f64(0.0, 60.0));
                let c = rng.range_f64(0.1, 3.0);
                let mut room = p.x_m.min(p.y_m).min(60.0 - p.x_m).min(60.0 - p.y_m);
                for cell in (0..12).flat_map(|y| (0..12).map(move |x| Cell::new(x, y))) {
                    if g.is_no_fly(cell) {
                        room = room.min(g.dist_to_cell(cell, p));
                    }
                }
                let want = if room >= 2.0 * c { c } else { 0.5 * room };
                let got = end_clearance_m(&g, p, c);
                assert!((got - want).abs() < 1e-12, "{p:?} c {c}: {got} vs {want}");
            }
        }
    }
}
