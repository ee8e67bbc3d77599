//! The messages that cross Zenoh, grouped by direction.
//!
//! Frames and units (the same as the rest of riskplan): world coordinates in metres, `x_m`
//! east and `y_m` north from the map's south-west corner; headings in radians
//! counter-clockwise from east; cells `x` = column, `y` = row from the map file's top line.
//!
//! Every message is wrapped by the codec in an envelope `{wire_version, kind, body}`; the
//! types here are the bodies. They avoid serde features that a non-self-describing format
//! cannot carry (no `flatten`, no internally tagged or untagged enums, no skipped fields), so
//! the same types go through bincode and JSON.

use serde::{Deserialize, Serialize};

use crate::delta::{MapDelta, VersionedMap};
use crate::geo::GeoRef;
use crate::grid::{Cell, GridError, Point, RiskGrid};
use crate::riskmodel::events::Event;
use crate::search::{Algorithm, PlanError};
use crate::smooth::{Pose, Trajectory};

use super::keys::UavId;

/// The wire version every envelope carries. Bump it on any incompatible change (for bincode
/// that is any change to a message's fields).
pub const WIRE_VERSION: u16 = 1;

/// A message type that can be put in an envelope.
pub trait WireMessage: Serialize + serde::de::DeserializeOwned {
    /// The `kind` tag of the envelope: the decoder rejects a message of another kind.
    const KIND: &'static str;
    /// Largest encoded size accepted, checked before anything is decoded.
    const MAX_BYTES: usize;
}

const KIB: usize = 1024;
const MIB: usize = 1024 * 1024;

// ---------------------------------------------------------------------------------------
// Publisher -> planners (and anyone): snapshot, delta, heartbeat.
// ---------------------------------------------------------------------------------------

/// The whole risk-map at one epoch and version (reply of the snapshot queryable).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapSnapshot {
    /// Publisher run id; a new epoch means "forget everything, resync".
    pub epoch: u64,
    /// Map version within the epoch; deltas go `base_version -> version`.
    pub version: u64,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Side of a square cell, metres.
    pub cell_size_m: f64,
    /// Floor of flyable risk-costs (`r_min` of the paper).
    pub r_min: f64,
    /// Geo-reference of the south-west corner, when the map has one.
    pub geo: Option<GeoRef>,
    /// Risk-costs in `[0, 1]`, row-major from the top row; `>= 1` is no-fly.
    pub values: Vec<f32>,
}

impl MapSnapshot {
    pub fn from_map(map: &VersionedMap) -> Self {
        let g = &map.grid;
        Self {
            epoch: map.epoch,
            version: map.version,
            width: g.width(),
            height: g.height(),
            cell_size_m: g.cell_size_m(),
            r_min: g.r_min(),
            geo: g.geo().copied(),
            values: g.values().to_vec(),
        }
    }

    /// Rebuilds the map, validating every value (a snapshot is untrusted input).
    pub fn into_map(self) -> Result<VersionedMap, GridError> {
        let grid = RiskGrid::new(
            self.width,
            self.height,
            self.cell_size_m,
            self.r_min,
            self.values,
        )?
        .with_geo(self.geo);
        Ok(VersionedMap::new(grid, self.epoch, self.version))
    }
}

impl WireMessage for MapSnapshot {
    const KIND: &'static str = "map_snapshot";
    /// A 4096 x 4096 map is 64 MiB in bincode and about 90 MiB in JSON.
    const MAX_BYTES: usize = 512 * MIB;
}

/// Optional body of a snapshot query; only its encoding matters (the reply mirrors it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct SnapshotRequest {}

impl WireMessage for SnapshotRequest {
    const KIND: &'static str = "snapshot_request";
    const MAX_BYTES: usize = 4 * KIB;
}

impl WireMessage for MapDelta {
    const KIND: &'static str = "map_delta";
    const MAX_BYTES: usize = 512 * MIB;
}

/// Put about once a second with the latest version, so that a lost *last* delta is noticed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Heartbeat {
    pub epoch: u64,
    pub version: u64,
    /// Node id of the publisher.
    pub publisher: String,
    /// Nominal period, milliseconds.
    pub period_ms: u32,
}

impl WireMessage for Heartbeat {
    const KIND: &'static str = "heartbeat";
    const MAX_BYTES: usize = 4 * KIB;
}

// ---------------------------------------------------------------------------------------
// Client (UAV) -> planner: plan request; planner -> client: plan reply / error.
// ---------------------------------------------------------------------------------------

/// Where the path must end. The heading is optional: without one the smoother picks the
/// heading of the last leg.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Goal {
    pub x_m: f64,
    pub y_m: f64,
    #[serde(default)]
    pub heading_rad: Option<f64>,
}

impl Goal {
    pub fn point(&self) -> Point {
        Point::new(self.x_m, self.y_m)
    }
}

fn default_k() -> f64 {
    0.75
}
fn default_true() -> bool {
    true
}

/// Options of a plan request. Every field has a default, so `{}` is valid JSON.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RequestOptions {
    /// `riskastar` (default), `astar` or `rastar`.
    #[serde(default)]
    pub algorithm: Algorithm,
    /// Heuristic weight `k` (Eq. 5); 0.75 by default, `[0, 10]`.
    #[serde(default = "default_k")]
    pub k: f64,
    /// Run the line-of-sight post-optimization (paper Alg. 2). Default true.
    #[serde(default = "default_true")]
    pub post_opt: bool,
    /// Dubins turn radius, metres; `None` = the service's default, `0` = no smoothing.
    #[serde(default)]
    pub turn_radius_m: Option<f64>,
}

impl Default for RequestOptions {
    fn default() -> Self {
        Self {
            algorithm: Algorithm::RiskAStar,
            k: default_k(),
            post_opt: true,
            turn_radius_m: None,
        }
    }
}

/// A plan query on `<prefix>/uav/<id>/plan`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanRequest {
    /// Must equal the `<id>` of the key the query was sent on.
    pub uav_id: UavId,
    /// Client-chosen id echoed in the reply.
    #[serde(default)]
    pub request_id: u64,
    /// Where the UAV is (or will be) when it starts the path, with its heading.
    pub start: Pose,
    pub goal: Goal,
    #[serde(default)]
    pub options: RequestOptions,
}

impl PlanRequest {
    /// Checks what serde cannot: finite numbers and option ranges.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(format!("{name} must be a finite number, got {v}"))
            }
        };
        finite("start.x_m", self.start.x_m)?;
        finite("start.y_m", self.start.y_m)?;
        finite("start.heading_rad", self.start.heading_rad)?;
        finite("goal.x_m", self.goal.x_m)?;
        finite("goal.y_m", self.goal.y_m)?;
        if let Some(h) = self.goal.heading_rad {
            finite("goal.heading_rad", h)?;
        }
        let k = self.options.k;
        if !(k.is_finite() && (0.0..=10.0).contains(&k)) {
            return Err(format!("options.k must lie in [0, 10], got {k}"));
        }
        if let Some(r) = self.options.turn_radius_m
            && !(r.is_finite() && (0.0..=10_000.0).contains(&r))
        {
            return Err(format!(
                "options.turn_radius_m must lie in [0, 10000] metres, got {r}"
            ));
        }
        Ok(())
    }
}

impl WireMessage for PlanRequest {
    const KIND: &'static str = "plan_request";
    const MAX_BYTES: usize = 16 * KIB;
}

/// Numbers describing a planned path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathMetrics {
    /// Risk-cost of the grid path (Eq. 8-9), metres x risk.
    pub grid_cost: f64,
    /// Length of the grid path, metres.
    pub grid_length_m: f64,
    /// Exact risk integral of `waypoints`, metres x risk.
    pub cost: f64,
    /// Length of `waypoints`, metres.
    pub length_m: f64,
    /// `cost / length_m`.
    pub avg_risk: f64,
    /// Length of the Dubins trajectory, metres, when there is one.
    pub trajectory_length_m: Option<f64>,
    /// Cells expanded by the search (or the repair).
    pub expanded: u64,
    /// Wall time spent planning on the service, milliseconds.
    pub plan_time_ms: f64,
}

/// A path as flown: the grid cells, the (post-optimized) waypoints and the Dubins trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannedPath {
    /// Grid cells of the path, from the start cell to the goal cell: the search's
    /// 8-connected chain for a plan; for a repair, the cells the waypoints touch.
    pub cells: Vec<Cell>,
    /// World-frame polyline from the start to the goal (post-optimized when asked).
    pub waypoints: Vec<Point>,
    /// Dubins smoothing of the waypoints; `None` when smoothing is off (turn radius 0) or
    /// not possible (then the UAV flies the waypoints).
    pub trajectory: Option<Trajectory>,
    /// The pose the path starts from (the predicted pose for a repair).
    pub start: Pose,
    pub metrics: PathMetrics,
}

/// Successful reply to a [`PlanRequest`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanReply {
    pub uav_id: UavId,
    /// The request's `request_id`.
    pub request_id: u64,
    /// Path revision for this UAV; strictly increasing, the same value is then put on the
    /// path key.
    pub revision: u64,
    pub map_epoch: u64,
    pub map_version: u64,
    pub algorithm: Algorithm,
    pub path: PlannedPath,
}

impl WireMessage for PlanReply {
    const KIND: &'static str = "plan_reply";
    const MAX_BYTES: usize = 64 * MIB;
}

// ---------------------------------------------------------------------------------------
// Planner -> UAV: path updates.
// ---------------------------------------------------------------------------------------

/// Why a new path revision was published.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PathReason {
    /// Answer to a plan request.
    Planned,
    /// A map delta raised the risk on the held path; repaired by Borderland.
    RepairedBorderland,
    /// Repaired by D* Lite.
    RepairedDstarLite,
    /// Repaired by a full riskA* replan from the predicted pose.
    RepairedFull,
    /// The map was resynchronised (new epoch or gap) and the path replanned.
    Resynced,
    /// No flyable path from the predicted pose to the goal exists on the new map: the path
    /// is the single point where the UAV must hold. Every later map change retries.
    NoPath,
}

/// Put on `<prefix>/uav/<id>/path` by the planner. UAVs accept only newer revisions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathUpdate {
    pub uav_id: UavId,
    pub revision: u64,
    pub map_epoch: u64,
    pub map_version: u64,
    pub reason: PathReason,
    pub path: PlannedPath,
}

impl WireMessage for PathUpdate {
    const KIND: &'static str = "path_update";
    const MAX_BYTES: usize = 64 * MIB;
}

// ---------------------------------------------------------------------------------------
// UAV -> planner: state.
// ---------------------------------------------------------------------------------------

/// What the UAV is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum UavMode {
    /// On the ground or hovering without a path.
    #[default]
    Idle,
    /// Flying the path of `path_revision`.
    Following,
    /// Holding position, waiting for a (new) path.
    Holding,
    /// Lost contact with the planners; flying its failsafe.
    Failsafe,
    /// Reached the goal of its path.
    Arrived,
}

/// Put on `<prefix>/uav/<id>/state` by the UAV (about 10 Hz).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UavState {
    pub uav_id: UavId,
    pub pose: Pose,
    /// Ground speed, metres per second.
    pub speed_mps: f64,
    /// Revision of the path being flown; 0 = none.
    pub path_revision: u64,
    /// Distance flown along that path (its trajectory, else its waypoints), metres.
    pub progress_m: f64,
    pub mode: UavMode,
    /// Sender's sequence number (increasing), lets receivers drop reordered states.
    pub seq: u64,
}

impl WireMessage for UavState {
    const KIND: &'static str = "uav_state";
    const MAX_BYTES: usize = 4 * KIB;
}

// ---------------------------------------------------------------------------------------
// Operator -> publisher: events.
// ---------------------------------------------------------------------------------------

/// A risk-model event on the wire. In JSON it is the event itself (`{"kind": "no_fly_zone",
/// "rect": [...]}`); bincode cannot carry an internally tagged enum, so there it travels as
/// that JSON text inside a string.
#[derive(Debug, Clone, PartialEq)]
pub struct WireEvent(pub Event);

impl Serialize for WireEvent {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if s.is_human_readable() {
            self.0.serialize(s)
        } else {
            let j = serde_json::to_string(&self.0).map_err(serde::ser::Error::custom)?;
            s.serialize_str(&j)
        }
    }
}

impl<'de> Deserialize<'de> for WireEvent {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        if d.is_human_readable() {
            Event::deserialize(d).map(WireEvent)
        } else {
            let j = String::deserialize(d)?;
            serde_json::from_str(&j)
                .map(WireEvent)
                .map_err(serde::de::Error::custom)
        }
    }
}

/// A query on `<prefix>/riskmap/events`: schedule one event on the running publisher.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventRequest {
    #[serde(default)]
    pub request_id: u64,
    pub event: WireEvent,
    /// Start time on the publisher's scenario clock, seconds; `None` = now.
    #[serde(default)]
    pub at_s: Option<f64>,
}

impl WireMessage for EventRequest {
    const KIND: &'static str = "event_request";
    const MAX_BYTES: usize = MIB;
}

/// Reply to an [`EventRequest`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventReply {
    pub request_id: u64,
    /// When the event starts on the scenario clock, seconds.
    pub at_s: f64,
    pub map_epoch: u64,
    /// Map version after the publisher applied what was due (the event itself when it
    /// starts now and changes the map).
    pub map_version: u64,
}

impl WireMessage for EventReply {
    const KIND: &'static str = "event_reply";
    const MAX_BYTES: usize = 4 * KIB;
}

// ---------------------------------------------------------------------------------------
// Errors.
// ---------------------------------------------------------------------------------------

/// Numeric error codes, stable across versions (documented in `docs/protocol.md`).
/// 1xx: the message itself; 2xx: planning; 3xx: fleet and events; 5xx: the service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u16)]
pub enum ErrorCode {
    /// The payload could not be decoded (bad bincode / JSON, wrong field types).
    Malformed = 100,
    /// The payload has bytes after the message.
    TrailingBytes = 101,
    /// The payload is larger than the message kind allows.
    TooLarge = 102,
    /// The envelope's `wire_version` is not ours.
    WireVersion = 103,
    /// The envelope's `kind` is not the one this key expects.
    WrongKind = 104,
    /// The Zenoh encoding is neither bincode nor JSON.
    UnsupportedEncoding = 105,
    /// Decoded, but a field is invalid (id mismatch, NaN, option out of range).
    InvalidRequest = 106,
    /// The query had no payload.
    EmptyPayload = 107,
    /// The planner has no map yet.
    NoMap = 200,
    StartOutsideMap = 201,
    GoalOutsideMap = 202,
    StartInNoFly = 203,
    GoalInNoFly = 204,
    /// Start and goal are not connected by flyable cells.
    NoPath = 205,
    /// The time or expansion budget ran out.
    Timeout = 206,
    /// Planning was cancelled (service shutting down).
    Cancelled = 207,
    /// The planner rejected an option.
    BadOption = 208,
    /// The operator event was rejected (bad geometry, unknown id).
    EventRejected = 300,
    /// Unexpected failure inside the service.
    Internal = 500,
    /// The service is shutting down or overloaded.
    Unavailable = 503,
}

impl ErrorCode {
    /// Every code, in order. A new variant must be added here too (the exhaustive `name`
    /// match reminds you; the docs table and the round-trip test iterate this list).
    pub const ALL: [ErrorCode; 20] = [
        ErrorCode::Malformed,
        ErrorCode::TrailingBytes,
        ErrorCode::TooLarge,
        ErrorCode::WireVersion,
        ErrorCode::WrongKind,
        ErrorCode::UnsupportedEncoding,
        ErrorCode::InvalidRequest,
        ErrorCode::EmptyPayload,
        ErrorCode::NoMap,
        ErrorCode::StartOutsideMap,
        ErrorCode::GoalOutsideMap,
        ErrorCode::StartInNoFly,
        ErrorCode::GoalInNoFly,
        ErrorCode::NoPath,
        ErrorCode::Timeout,
        ErrorCode::Cancelled,
        ErrorCode::BadOption,
        ErrorCode::EventRejected,
        ErrorCode::Internal,
        ErrorCode::Unavailable,
    ];

    pub fn code(self) -> u16 {
        self as u16
    }

    pub fn from_code(code: u16) -> Option<Self> {
        Self::ALL.iter().copied().find(|c| c.code() == code)
    }

    /// Short snake_case name (for logs and docs). Adding a variant? Add it to [`Self::ALL`].
    pub fn name(self) -> &'static str {
        match self {
            ErrorCode::Malformed => "malformed",
            ErrorCode::TrailingBytes => "trailing_bytes",
            ErrorCode::TooLarge => "too_large",
            ErrorCode::WireVersion => "wire_version",
            ErrorCode::WrongKind => "wrong_kind",
            ErrorCode::UnsupportedEncoding => "unsupported_encoding",
            ErrorCode::InvalidRequest => "invalid_request",
            ErrorCode::EmptyPayload => "empty_payload",
            ErrorCode::NoMap => "no_map",
            ErrorCode::StartOutsideMap => "start_outside_map",
            ErrorCode::GoalOutsideMap => "goal_outside_map",
            ErrorCode::StartInNoFly => "start_in_no_fly",
            ErrorCode::GoalInNoFly => "goal_in_no_fly",
            ErrorCode::NoPath => "no_path",
            ErrorCode::Timeout => "timeout",
            ErrorCode::Cancelled => "cancelled",
            ErrorCode::BadOption => "bad_option",
            ErrorCode::EventRejected => "event_rejected",
            ErrorCode::Internal => "internal",
            ErrorCode::Unavailable => "unavailable",
        }
    }
}

impl ErrorCode {
    /// When the code is sent (the docs table is generated from this).
    pub fn description(self) -> &'static str {
        match self {
            ErrorCode::Malformed => {
                "the payload does not decode (bad bincode or JSON, a wrong field type, an unknown field, a bad UAV id)"
            }
            ErrorCode::TrailingBytes => "bytes follow the message",
            ErrorCode::TooLarge => {
                "the payload is larger than its kind allows (checked before decoding)"
            }
            ErrorCode::WireVersion => "the envelope's `wire_version` is not the receiver's",
            ErrorCode::WrongKind => "the envelope's `kind` is not what the key expects",
            ErrorCode::UnsupportedEncoding => {
                "the Zenoh encoding is neither JSON nor bincode (octet-stream)"
            }
            ErrorCode::InvalidRequest => {
                "decoded, but a value is invalid: NaN, an option out of range, `uav_id` not the key's"
            }
            ErrorCode::EmptyPayload => "the query carried no payload",
            ErrorCode::NoMap => "the planner has no risk-map yet",
            ErrorCode::StartOutsideMap => "the start is outside the map",
            ErrorCode::GoalOutsideMap => "the goal is outside the map",
            ErrorCode::StartInNoFly => "the start lies in a no-fly cell",
            ErrorCode::GoalInNoFly => "the goal lies in a no-fly cell",
            ErrorCode::NoPath => "no flyable path joins start and goal",
            ErrorCode::Timeout => {
                "the time or expansion budget ran out (or every planning slot stayed busy)"
            }
            ErrorCode::Cancelled => "the planner is shutting down",
            ErrorCode::BadOption => "the planner rejected an option",
            ErrorCode::EventRejected => {
                "the publisher cannot apply the event (invalid field, or an event kind this map cannot carry)"
            }
            ErrorCode::Internal => "an unexpected failure inside the service",
            ErrorCode::Unavailable => "the service is shutting down or tracks too many UAVs",
        }
    }
}

impl From<&PlanError> for ErrorCode {
    /// The one mapping from planner failures to wire codes.
    fn from(e: &PlanError) -> Self {
        match e {
            PlanError::StartOutside(_) => ErrorCode::StartOutsideMap,
            PlanError::GoalOutside(_) => ErrorCode::GoalOutsideMap,
            PlanError::StartInNoFly(_) => ErrorCode::StartInNoFly,
            PlanError::GoalInNoFly(_) => ErrorCode::GoalInNoFly,
            PlanError::NoPath { .. } => ErrorCode::NoPath,
            PlanError::BudgetExhausted { .. } => ErrorCode::Timeout,
            PlanError::Cancelled { .. } => ErrorCode::Cancelled,
            PlanError::BadOption(_) => ErrorCode::BadOption,
            PlanError::OutOfMemory { .. } => ErrorCode::Internal,
        }
    }
}

impl Serialize for ErrorCode {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u16(self.code())
    }
}

impl<'de> Deserialize<'de> for ErrorCode {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let n = u16::deserialize(d)?;
        ErrorCode::from_code(n)
            .ok_or_else(|| serde::de::Error::custom(format!("unknown error code {n}")))
    }
}

impl std::fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.code(), self.name())
    }
}

/// An error reply (sent with Zenoh `reply_err`), in the request's encoding.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ErrorReply {
    pub code: ErrorCode,
    /// Human-readable detail naming the field and value at fault.
    pub message: String,
    /// The request's `request_id` when it could be read, else 0.
    pub request_id: u64,
}

impl ErrorReply {
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
            request_id: 0,
        }
    }
    pub fn with_request_id(mut self, id: u64) -> Self {
        self.request_id = id;
        self
    }
}

impl std::fmt::Display for ErrorReply {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "error {}: {}", self.code, self.message)
    }
}

impl WireMessage for ErrorReply {
    const KIND: &'static str = "error";
    const MAX_BYTES: usize = 64 * KIB;
}
