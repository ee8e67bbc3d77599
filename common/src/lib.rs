//! The pure planning core of riskplan (Primatesta, Guglieri & Rizzo, "A Risk-Aware Path
//! Planning Strategy for UAVs in Urban Environments", JIRS 2019).
//!
//! No I/O, no async, no clock: time budgets come in as closures, randomness as seeds, files
//! as bytes. Everything here is deterministic and can be tested and benchmarked alone.

pub mod borderland;
pub mod colors;
pub mod delta;
pub mod dstar_lite;
pub mod dubins;
pub mod export;
pub mod formats;
pub mod geo;
pub mod grid;
pub mod landmarks;
pub mod los;
pub mod memo;
pub mod path;
pub mod postopt;
pub mod repair;
pub mod riskmodel;
pub mod rng;
pub mod search;
pub mod smooth;
pub mod wire;

pub use delta::{DeltaError, DiffMap, MapDelta, Patch, VersionedMap};
pub use grid::{Cell, GridError, Point, RiskGrid};
pub use path::{GridPath, Polyline};
pub use search::{Algorithm, Budget, PlanError, PlanOptions, Searcher, plan};
