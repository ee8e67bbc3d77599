//! Dubins curves (paper Sec. 5, Eq. 15-18): the shortest path between two poses for a
//! vehicle that moves forward at unit speed with a bounded turn rate.
//!
//! With the state `q = (x, y, theta)`, `x' = cos(theta)`, `y' = sin(theta)`,
//! `theta' = u / rho` and `u in {-1, 0, 1}` (Eq. 15-17), Dubins showed that a shortest path is
//! one of six words of three primitives: LSL, LSR, RSL, RSR, RLR, LRL (Eq. 18). L is a left
//! (counter-clockwise, `u = 1`) arc of radius `rho`, R a right arc (`u = -1`) and S a straight.
//! Headings are radians counter-clockwise from east, like everywhere in riskplan.
//!
//! Each word is solved here geometrically: the two turning circles at the ends, their outer
//! tangent (LSL, RSR), inner tangent (LSR, RSL) or a third circle touching both (RLR, LRL).
//!
//! # The tangency bug we avoid
//! Walker's C library and the `dubins_paths` crate 3.3.0 (a port of it) solve LSL and LSR from
//! a squared tangent length `p^2` and reject the word when `p^2 < 0`. When the goal lies
//! exactly on a start turning circle (so the tangent has length zero), rounding makes `p^2`
//! about `-1e-16`, the correct word is rejected, and a path about five times too long wins:
//! (0,0,0) -> (1,1,pi/2) with `rho = 1` gives 7.854 instead of pi/2. Smoothing grid paths
//! (headings at multiples of 45 degrees, radius tied to the cell size) hits exactly this case.
//! Here a squared length that is negative only by rounding (`>= -1e-9` times the scale of the
//! input) is clamped to zero, a zero-length tangent between coincident circles is handled
//! as a single arc, and an arc of `2*pi - 1e-9` or more (a full loop made of rounding) is
//! snapped to zero. See `docs/dubins.md`.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use serde::{Deserialize, Serialize};

use crate::grid::Point;

/// Relative tolerance for "zero up to rounding" (tangent lengths, circle distances).
const TOL: f64 = 1e-9;
/// An arc this close to a full turn is a rounding artefact of an arc of zero length.
const ANGLE_SNAP: f64 = 1e-9;

/// A pose: position in the world frame (metres, x east, y north) and heading in radians
/// counter-clockwise from east.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Pose {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
}

impl Pose {
    pub const fn new(x_m: f64, y_m: f64, heading_rad: f64) -> Self {
        Self {
            x_m,
            y_m,
            heading_rad,
        }
    }

    /// The pose at `p` heading `heading_rad`.
    pub const fn at(p: Point, heading_rad: f64) -> Self {
        Self::new(p.x_m, p.y_m, heading_rad)
    }

    pub const fn point(&self) -> Point {
        Point::new(self.x_m, self.y_m)
    }

    fn is_finite(&self) -> bool {
        self.x_m.is_finite() && self.y_m.is_finite() && self.heading_rad.is_finite()
    }
}

/// `a.rem_euclid(TAU)`, bit for bit, without the library's `fmod` (a software routine on
/// this target, and the solver's angles are nearly always within a turn or two of the
/// range): for `a` in `(-2 pi, 2 pi)` the remainder is `a`, `a + 2 pi` or `a - 2 pi`, the
/// last two exact by Sterbenz's lemma, as `fmod`'s is. Other values (and `-2 pi` itself,
/// whose remainder is `-0.0`) go to `rem_euclid`.
#[inline]
pub fn rem_tau(a: f64) -> f64 {
    if (0.0..TAU).contains(&a) {
        a
    } else if a > -TAU && a < 0.0 {
        a + TAU
    } else if (TAU..2.0 * TAU).contains(&a) {
        a - TAU
    } else {
        a.rem_euclid(TAU)
    }
}

/// Wraps an angle to `[-pi, pi)`.
pub fn wrap_pi(a: f64) -> f64 {
    rem_tau(a + PI) - PI
}

/// Wraps an angle to `[0, 2*pi)`, snapping rounding-made full turns to zero.
fn arc(a: f64) -> f64 {
    let r = rem_tau(a);
    if r >= TAU - ANGLE_SNAP { 0.0 } else { r }
}

/// One motion primitive: the control `u` of Eq. 17.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Steer {
    Left,
    Straight,
    Right,
}

impl Steer {
    /// The normalised control `u` of Eq. 17: 1 (left), 0 (straight), -1 (right).
    pub const fn u(self) -> f64 {
        match self {
            Steer::Left => 1.0,
            Steer::Straight => 0.0,
            Steer::Right => -1.0,
        }
    }
}

/// The six Dubins words (Eq. 18).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Word {
    LSL,
    LSR,
    RSL,
    RSR,
    RLR,
    LRL,
}

impl Word {
    /// All words, in the order ties are broken (the first shortest wins).
    pub const ALL: [Word; 6] = [
        Word::LSL,
        Word::LSR,
        Word::RSL,
        Word::RSR,
        Word::RLR,
        Word::LRL,
    ];

    /// The three primitives of the word.
    pub const fn steers(self) -> [Steer; 3] {
        use Steer::{Left as L, Right as R, Straight as S};
        match self {
            Word::LSL => [L, S, L],
            Word::LSR => [L, S, R],
            Word::RSL => [R, S, L],
            Word::RSR => [R, S, R],
            Word::RLR => [R, L, R],
            Word::LRL => [L, R, L],
        }
    }

    pub const fn name(self) -> &'static str {
        match self {
            Word::LSL => "LSL",
            Word::LSR => "LSR",
            Word::RSL => "RSL",
            Word::RSR => "RSR",
            Word::RLR => "RLR",
            Word::LRL => "LRL",
        }
    }

    /// The mirror word (left and right swapped), which solves the mirrored problem.
    pub const fn mirrored(self) -> Word {
        match self {
            Word::LSL => Word::RSR,
            Word::LSR => Word::RSL,
            Word::RSL => Word::LSR,
            Word::RSR => Word::LSL,
            Word::RLR => Word::LRL,
            Word::LRL => Word::RLR,
        }
    }
}

impl std::fmt::Display for Word {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a Dubins path could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DubinsError {
    #[error("turn radius must be a finite positive number of metres, got {0}")]
    BadRadius(f64),
    #[error("{which} pose has a non-finite coordinate or heading: {pose:?}")]
    NonFinitePose { which: &'static str, pose: Pose },
    #[error("no {0} path joins these poses")]
    NoPath(Word),
}

/// A Dubins path: from `start`, the three primitives of `word` with the given lengths (metres)
/// on circles of radius `radius_m`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DubinsPath {
    pub start: Pose,
    pub radius_m: f64,
    pub word: Word,
    pub lengths_m: [f64; 3],
}

/// The problem in the unit-radius frame, translated to the start.
struct Unit {
    dx: f64,
    dy: f64,
    th0: f64,
    th1: f64,
    /// `sin_cos` of `th0` and `th1`, shared by the six words.
    sc0: (f64, f64),
    sc1: (f64, f64),
    /// Magnitude of the inputs in radii: rounding errors grow with it.
    scale: f64,
}

impl Unit {
    fn new(q0: Pose, q1: Pose, rho: f64) -> Self {
        Self {
            dx: (q1.x_m - q0.x_m) / rho,
            dy: (q1.y_m - q0.y_m) / rho,
            th0: q0.heading_rad,
            th1: q1.heading_rad,
            sc0: q0.heading_rad.sin_cos(),
            sc1: q1.heading_rad.sin_cos(),
            scale: 1.0 + (q0.x_m.abs() + q0.y_m.abs() + q1.x_m.abs() + q1.y_m.abs()) / rho,
        }
    }
}

type V2 = (f64, f64);

fn sub(a: V2, b: V2) -> V2 {
    (a.0 - b.0, a.1 - b.1)
}
/// The length of `v`, as `sqrt(x^2 + y^2)`: poses are map coordinates, far from overflow, and
/// `hypot` costs ten times as much.
fn norm(v: V2) -> f64 {
    (v.0 * v.0 + v.1 * v.1).sqrt()
}
fn angle(v: V2) -> f64 {
    v.1.atan2(v.0)
}

/// Normalised segment lengths `[t, p, q]` (radians, radii, radians) of `word`, or `None` when
/// the word cannot join the poses, or when its straight alone is at least `beat` long (then
/// its total, arcs being >= 0, could not be below `beat`: the angles are not computed).
fn solve(word: Word, u: &Unit, beat: f64) -> Option<[f64; 3]> {
    let (s0, c0) = u.sc0;
    let (s1, c1) = u.sc1;
    // Turning-circle centres (unit radius): left and right of the start and of the goal.
    let a_l = (-s0, c0);
    let a_r = (s0, -c0);
    let b_l = (u.dx - s1, u.dy + c1);
    let b_r = (u.dx + s1, u.dy - c1);
    let tol = TOL * u.scale;
    match word {
        // Outer tangent: the straight is parallel to the line of centres and as long.
        Word::LSL | Word::RSR => {
            let left = word == Word::LSL;
            let v = if left { sub(b_l, a_l) } else { sub(b_r, a_r) };
            let d = norm(v);
            if d <= tol {
                // Same circle: a single arc. (Its direction from rounding noise would decide
                // between the arc and the arc plus a full loop.)
                let turn = if left { u.th1 - u.th0 } else { u.th0 - u.th1 };
                return Some([arc(turn), 0.0, 0.0]);
            }
            if d >= beat {
                return None;
            }
            let psi = angle(v);
            Some(if left {
                [arc(psi - u.th0), d, arc(u.th1 - psi)]
            } else {
                [arc(u.th0 - psi), d, arc(psi - u.th1)]
            })
        }
        // Inner tangent: |centre distance|^2 = p^2 + 4. This is where the shared bug lives:
        // p^2 slightly below zero is rounding, not infeasibility.
        Word::LSR | Word::RSL => {
            let left_first = word == Word::LSR;
            let v = if left_first {
                sub(b_r, a_l)
            } else {
                sub(b_l, a_r)
            };
            let p2 = v.0 * v.0 + v.1 * v.1 - 4.0;
            if p2 < -tol {
                return None;
            }
            let p = p2.max(0.0).sqrt();
            if p >= beat {
                return None;
            }
            let off = 2.0_f64.atan2(p);
            Some(if left_first {
                let psi = angle(v) + off;
                [arc(psi - u.th0), p, arc(psi - u.th1)]
            } else {
                let psi = angle(v) - off;
                [arc(u.th0 - psi), p, arc(u.th1 - psi)]
            })
        }
        // A middle circle touching both end circles (centres 2 apart from it).
        Word::LRL | Word::RLR => {
            let lrl = word == Word::LRL;
            let (a, b) = if lrl { (a_l, b_l) } else { (a_r, b_r) };
            let v = sub(b, a);
            let d = norm(v);
            if d > 4.0 + tol {
                return None;
            }
            let gamma = (d / 4.0).min(1.0).acos();
            let phi = if d > 0.0 { angle(v) } else { 0.0 };
            let mut best: Option<[f64; 3]> = None;
            for sign in [1.0, -1.0] {
                let dir = phi + sign * gamma;
                let c = (a.0 + 2.0 * dir.cos(), a.1 + 2.0 * dir.sin());
                let cand = if lrl {
                    let h1 = dir + FRAC_PI_2;
                    let h2 = angle(sub(b, c)) - FRAC_PI_2;
                    [arc(h1 - u.th0), arc(h1 - h2), arc(u.th1 - h2)]
                } else {
                    let h1 = dir - FRAC_PI_2;
                    let h2 = angle(sub(b, c)) + FRAC_PI_2;
                    [arc(u.th0 - h1), arc(h2 - h1), arc(h2 - u.th1)]
                };
                if best.is_none_or(|b| cand.iter().sum::<f64>() < b.iter().sum::<f64>()) {
                    best = Some(cand);
                }
            }
            best
        }
    }
}

fn check_inputs(q0: Pose, q1: Pose, rho: f64) -> Result<(), DubinsError> {
    if !(rho.is_finite() && rho > 0.0) {
        return Err(DubinsError::BadRadius(rho));
    }
    if !q0.is_finite() {
        return Err(DubinsError::NonFinitePose {
            which: "start",
            pose: q0,
        });
    }
    if !q1.is_finite() {
        return Err(DubinsError::NonFinitePose {
            which: "goal",
            pose: q1,
        });
    }
    Ok(())
}

/// Moves `p` along one primitive by `len` metres on circles of radius `rho`. Arcs use the
/// chord (length `2 rho sin(a/2)`, direction `theta +- a/2`), which stays accurate for tiny
/// angles.
pub fn advance(p: Pose, steer: Steer, len: f64, rho: f64) -> Pose {
    let th = p.heading_rad;
    match steer {
        Steer::Straight => Pose::new(p.x_m + len * th.cos(), p.y_m + len * th.sin(), th),
        Steer::Left | Steer::Right => {
            let a = len / rho * steer.u();
            let chord = 2.0 * rho * (0.5 * a).sin().abs();
            let dir = th + 0.5 * a;
            Pose::new(p.x_m + chord * dir.cos(), p.y_m + chord * dir.sin(), th + a)
        }
    }
}

impl DubinsPath {
    /// The leg as bits (start pose, radius, word, the three lengths): two legs with the same
    /// bits are the same curve. A key for exact-input caches and for "kept bit for bit".
    pub(crate) fn bits(&self) -> [u64; 8] {
        let word = match self.word {
            Word::LSL => 0,
            Word::LSR => 1,
            Word::RSL => 2,
            Word::RSR => 3,
            Word::RLR => 4,
            Word::LRL => 5,
        };
        [
            self.start.x_m.to_bits(),
            self.start.y_m.to_bits(),
            self.start.heading_rad.to_bits(),
            self.radius_m.to_bits(),
            word,
            self.lengths_m[0].to_bits(),
            self.lengths_m[1].to_bits(),
            self.lengths_m[2].to_bits(),
        ]
    }

    /// The shortest of the six words from `q0` to `q1` with turn radius `rho` (metres).
    pub fn shortest(q0: Pose, q1: Pose, rho: f64) -> Result<Self, DubinsError> {
        Self::shortest_among(q0, q1, rho, &Word::ALL)
    }

    /// The shortest among `words` (`NoPath` with the first word when none fits).
    pub fn shortest_among(
        q0: Pose,
        q1: Pose,
        rho: f64,
        words: &[Word],
    ) -> Result<Self, DubinsError> {
        check_inputs(q0, q1, rho)?;
        let u = Unit::new(q0, q1, rho);
        let mut best: Option<(Word, [f64; 3], f64)> = None;
        for &w in words {
            // A word whose straight alone is not shorter than the best total so far cannot
            // win (the comparison below is strict), so its angles are not computed.
            let beat = best.map_or(f64::INFINITY, |b| b.2);
            if let Some(p) = solve(w, &u, beat) {
                let total = p[0] + p[1] + p[2];
                if best.is_none_or(|b| total < b.2) {
                    best = Some((w, p, total));
                }
            }
        }
        match best {
            Some((word, p, _)) => Ok(Self::from_unit(q0, rho, word, p)),
            None => Err(DubinsError::NoPath(
                words.first().copied().unwrap_or(Word::LSL),
            )),
        }
    }

    /// The path of one given word, or `NoPath` when that word cannot join the poses (CSC
    /// words with overlapping circles, CCC words with circles more than `4 rho` apart).
    pub fn path_of_word(q0: Pose, q1: Pose, rho: f64, word: Word) -> Result<Self, DubinsError> {
        check_inputs(q0, q1, rho)?;
        let u = Unit::new(q0, q1, rho);
        solve(word, &u, f64::INFINITY)
            .map(|p| Self::from_unit(q0, rho, word, p))
            .ok_or(DubinsError::NoPath(word))
    }

    fn from_unit(q0: Pose, rho: f64, word: Word, p: [f64; 3]) -> Self {
        Self {
            start: Pose::new(q0.x_m, q0.y_m, wrap_pi(q0.heading_rad)),
            radius_m: rho,
            word,
            lengths_m: [p[0] * rho, p[1] * rho, p[2] * rho],
        }
    }

    /// Total length in metres.
    pub fn length(&self) -> f64 {
        self.lengths_m[0] + self.lengths_m[1] + self.lengths_m[2]
    }

    /// The three primitives with their lengths (metres).
    pub fn segments(&self) -> [(Steer, f64); 3] {
        let s = self.word.steers();
        [
            (s[0], self.lengths_m[0]),
            (s[1], self.lengths_m[1]),
            (s[2], self.lengths_m[2]),
        ]
    }

    /// The poses where the second and third primitives start, and the end pose.
    pub fn knots(&self) -> [Pose; 3] {
        let mut p = self.start;
        let mut out = [p; 3];
        for (i, (steer, len)) in self.segments().into_iter().enumerate() {
            p = advance(p, steer, len, self.radius_m);
            out[i] = p;
        }
        out
    }

    /// The pose after `s_m` metres (clamped to `[0, length]`), heading in `[-pi, pi)`.
    pub fn sample(&self, s_m: f64) -> Pose {
        let mut rest = if s_m.is_nan() {
            0.0
        } else {
            s_m.clamp(0.0, self.length())
        };
        let mut p = self.start;
        for (steer, len) in self.segments() {
            let d = rest.min(len);
            p = advance(p, steer, d, self.radius_m);
            rest -= d;
            if rest <= 0.0 {
                break;
            }
        }
        Pose::new(p.x_m, p.y_m, wrap_pi(p.heading_rad))
    }

    /// Poses every `step_m` metres from the start, and the end pose last. A step that is not
    /// positive (or would give more than ten million samples) is widened.
    pub fn sample_many(&self, step_m: f64) -> Vec<Pose> {
        let len = self.length();
        let step = if step_m.is_finite() && step_m > 0.0 {
            step_m.max(len * 1e-7)
        } else {
            len.max(f64::MIN_POSITIVE)
        };
        let n = (len / step).floor() as usize;
        let sampler = Sampler::new(self);
        let mut out: Vec<Pose> = (0..=n)
            .map(|i| i as f64 * step)
            .filter(|&s| s < len)
            .map(|s| sampler.sample(s))
            .collect();
        out.push(self.endpoint());
        out
    }

    /// The end pose, heading in `[-pi, pi)`.
    pub fn endpoint(&self) -> Pose {
        let p = self.knots()[2];
        Pose::new(p.x_m, p.y_m, wrap_pi(p.heading_rad))
    }
}

/// [`DubinsPath::sample`] for many arc lengths on one path: the primitives' start poses are
/// computed once, so a sample advances along its own primitive only. The poses are exactly
/// those of [`DubinsPath::sample`] (the same operations on the same values).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sampler<'a> {
    path: &'a DubinsPath,
    /// The pose after each primitive (as `DubinsPath::sample` reaches it).
    after: [Pose; 3],
    length: f64,
}

impl<'a> Sampler<'a> {
    pub(crate) fn new(path: &'a DubinsPath) -> Self {
        Self {
            path,
            after: path.knots(),
            length: path.length(),
        }
    }

    /// The pose after `s_m` metres, as [`DubinsPath::sample`].
    pub(crate) fn sample(&self, s_m: f64) -> Pose {
        let mut rest = if s_m.is_nan() {
            0.0
        } else {
            s_m.clamp(0.0, self.length)
        };
        let mut p = self.path.start;
        for (i, (steer, len)) in self.path.segments().into_iter().enumerate() {
            let d = rest.min(len);
            // A whole primitive ends where `knots` put it (the same `advance` from the same
            // pose), so only a partial one is computed.
            p = if d == len {
                self.after[i]
            } else {
                advance(p, steer, d, self.path.radius_m)
            };
            rest -= d;
            if rest <= 0.0 {
                break;
            }
        }
        Pose::new(p.x_m, p.y_m, wrap_pi(p.heading_rad))
    }
}

/// The shortest Dubins path (see [`DubinsPath::shortest`]).
pub fn shortest(q0: Pose, q1: Pose, rho: f64) -> Result<DubinsPath, DubinsError> {
    DubinsPath::shortest(q0, q1, rho)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `rem_tau` is `rem_euclid(TAU)` to the bit, at the range's ends, their neighbours,
    /// signed zeros, far values, infinities and NaN, and on random angles.
    #[test]
    fn rem_tau_is_rem_euclid_bit_for_bit() {
        let same = |a: f64| {
            let (x, y) = (rem_tau(a), a.rem_euclid(TAU));
            assert!(
                x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()),
                "{a:e}: {x:e} / {y:e}"
            );
        };
        for b in [0.0, TAU, -TAU, 2.0 * TAU, -2.0 * TAU, PI, -PI, 3.0 * TAU] {
            let mut v = b;
            for _ in 0..4 {
                v = f64::next_down(v);
            }
            for _ in 0..9 {
                same(v);
                same(-v);
                v = f64::next_up(v);
            }
        }
        for a in [
            -0.0,
            1e-300,
            -1e-300,
            1e300,
            -1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ] {
            same(a);
        }
        let mut rng = crate::rng::SplitMix64::new(12);
        for _ in 0..200_000 {
            let scale = [1e-9, 1.0, 7.0, 13.0, 40.0, 1e6][rng.below(6) as usize];
            same(rng.range_f64(-scale, scale));
        }
    }

    fn close(a: Pose, b: Pose, tol: f64) -> bool {
        (a.x_m - b.x_m).abs() <= tol
            && (a.y_m - b.y_m).abs() <= tol
            && wrap_pi(a.heading_rad - b.heading_rad).abs() <= tol
    }

    /// Skipping the words whose straight cannot beat the best total picks exactly the path
    /// that solving every word and keeping the first strictly shortest picks.
    #[test]
    fn skipping_hopeless_words_picks_the_same_path() {
        let mut rng = crate::rng::SplitMix64::new(31);
        let mut words = Word::ALL;
        for t in 0..20000 {
            let span = if t % 2 == 0 { 50.0 } else { 3.0 };
            let mut pose = || {
                Pose::new(
                    rng.range_f64(-span, span),
                    rng.range_f64(-span, span),
                    rng.range_f64(-4.0, 4.0),
                )
            };
            let (q0, q1) = (pose(), pose());
            let rho = rng.range_f64(0.5, 20.0);
            // Callers pass their own lists and orders; rotate through a few.
            words.rotate_left(1);
            let sub = &words[..2 + t % 5];
            let u = Unit::new(q0, q1, rho);
            let mut want: Option<(Word, [f64; 3], f64)> = None;
            for &w in sub {
                if let Some(p) = solve(w, &u, f64::INFINITY) {
                    let total = p[0] + p[1] + p[2];
                    if want.is_none_or(|b| total < b.2) {
                        want = Some((w, p, total));
                    }
                }
            }
            let got = DubinsPath::shortest_among(q0, q1, rho, sub);
            match want {
                Some((w, p, _)) => {
                    assert_eq!(got.unwrap(), DubinsPath::from_unit(q0, rho, w, p));
                }
                None => assert!(got.is_err()),
            }
        }
    }

    #[test]
    fn the_sampler_gives_exactly_the_samples_of_sample() {
        let mut rng = crate::rng::SplitMix64::new(7);
        for _ in 0..2000 {
            let mut pose = || {
                Pose::new(
                    rng.range_f64(-50.0, 50.0),
                    rng.range_f64(-50.0, 50.0),
                    rng.range_f64(-4.0, 4.0),
                )
            };
            let (q0, q1) = (pose(), pose());
            let rho = rng.range_f64(0.5, 20.0);
            let path = DubinsPath::shortest(q0, q1, rho).unwrap();
            let sampler = Sampler::new(&path);
            let l = path.length();
            let mut at: Vec<f64> = (0..=40).map(|i| l * i as f64 / 40.0).collect();
            at.extend([
                -1.0,
                f64::NAN,
                l + 1.0,
                path.lengths_m[0],
                path.lengths_m[0] + path.lengths_m[1],
            ]);
            for s in at {
                assert_eq!(sampler.sample(s), path.sample(s), "{path:?} at {s}");
            }
        }
    }

    #[test]
    fn tangency_case_is_a_quarter_arc() {
        let p = DubinsPath::shortest(
            Pose::new(0.0, 0.0, 0.0),
            Pose::new(1.0, 1.0, FRAC_PI_2),
            1.0,
        )
        .unwrap();
        assert!((p.length() - FRAC_PI_2).abs() < 1e-12, "{p:?}");
        assert!(close(p.endpoint(), Pose::new(1.0, 1.0, FRAC_PI_2), 1e-12));
    }

    #[test]
    fn every_word_ends_at_the_goal() {
        let q0 = Pose::new(1.0, -2.0, 0.3);
        let q1 = Pose::new(2.5, 0.5, 2.9);
        let mut found = 0;
        for w in Word::ALL {
            if let Ok(p) = DubinsPath::path_of_word(q0, q1, 1.3, w) {
                found += 1;
                assert!(close(p.endpoint(), q1, 1e-12), "{w}: {:?}", p.endpoint());
            }
        }
        assert!(found >= 4, "only {found} words fit");
    }

    #[test]
    fn bad_inputs_are_errors() {
        let q = Pose::default();
        assert_eq!(
            DubinsPath::shortest(q, q, 0.0),
            Err(DubinsError::BadRadius(0.0))
        );
        assert!(matches!(
            DubinsPath::shortest(Pose::new(f64::NAN, 0.0, 0.0), q, 1.0),
            Err(DubinsError::NonFinitePose { which: "start", .. })
        ));
        assert_eq!(
            DubinsPath::path_of_word(q, Pose::new(100.0, 0.0, 0.0), 1.0, Word::LRL),
            Err(DubinsError::NoPath(Word::LRL))
        );
    }

    #[test]
    fn sample_many_ends_at_endpoint() {
        let p =
            DubinsPath::shortest(Pose::new(0.0, 0.0, 0.0), Pose::new(5.0, 3.0, 1.0), 2.0).unwrap();
        let s = p.sample_many(0.1);
        assert_eq!(s.len(), (p.length() / 0.1).ceil() as usize + 1);
        assert!(close(*s.last().unwrap(), p.endpoint(), 0.0));
        assert!(close(s[0], p.start, 0.0));
    }
}
