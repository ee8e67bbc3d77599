//! The risk-map builder of the paper's Sec. 2: the casualty model (Eq. 2-3), input layers
//! (population density, sheltering, obstacles, no-fly zones) geo-referenced onto the grid,
//! a seeded built-in city, and dynamic events that turn into map deltas.
//!
//! Everything here is pure: parsers take text or bytes, randomness comes from a seed, time
//! comes in as an argument. Formulas, units, defaults and their sources are collected in
//! `docs/risk-model.md`.
//!
//! - [`casualty`]: P_casualty = P_crash x P_impact x P_fatality per flight hour and its
//!   normalisation to a risk-cost;
//! - [`profile`]: UAV profiles (mass, size, speed, failure rate) from TOML;
//! - [`raster`]: polygon scanline fill with clipping in the grid's world frame;
//! - [`osm`], [`geozones`], [`population`]: parsers for OpenStreetMap XML, ED-269 / ED-318 /
//!   GeoJSON zones, ESRI ASCII and GeoTIFF density grids and census tables;
//! - [`layers`]: the per-cell layers, their combination into a [`crate::RiskGrid`], and the
//!   [`World`] (layers + UAV + model parameters);
//! - [`city`]: the deterministic built-in city;
//! - [`events`]: crowds, temporary no-fly zones and time of day, scripted by a scenario, turned
//!   into patches by the [`EventEngine`].

pub mod casualty;
pub mod city;
pub mod events;
pub mod geozones;
pub mod layers;
pub mod osm;
pub mod population;
pub mod profile;
pub mod raster;

/// Most cells of a map built from layers. Building holds about 22 bytes a cell (land use,
/// density, sheltering, building height, no-fly mark, the risk-costs), so 2^27 cells take
/// about 3 GB; larger maps ran machines out of memory and aborted. Larger cells make them fit.
pub const MAX_BUILD_CELLS: u64 = 1 << 27;

pub use casualty::{CasualtyModel, Impact, ModelParams, Normalization};
pub use city::{CityParams, builtin_city};
pub use events::{Event, EventEngine, Scenario, ScenarioError, ScheduledEvent};
pub use layers::{LandUse, Landmark, Layers, World};
pub use profile::UavProfile;
pub use raster::{Fill, GridShape, Polygon};

/// A problem in an input (file, message, config section). Every variant names its source
/// (a file name or another label given by the caller) and the field or line at fault, so that
/// a CLI can print it as is.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    /// A field is missing, has the wrong type or an impossible value.
    #[error("{source_name}: field `{field}`: {message}")]
    Field {
        source_name: String,
        field: String,
        message: String,
    },
    /// The text is not well-formed (XML, JSON, TOML, CSV, ASCII grid).
    #[error("{source_name}: line {line}, column {column}: {message}")]
    Syntax {
        source_name: String,
        line: usize,
        column: usize,
        message: String,
    },
    /// A geometry lies entirely outside the map.
    #[error("{source_name}: {what} lies entirely outside the map ({detail})")]
    OutsideMap {
        source_name: String,
        what: String,
        detail: String,
    },
}

impl InputError {
    pub(crate) fn field(
        source: &str,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        InputError::Field {
            source_name: source.to_string(),
            field: field.into(),
            message: message.into(),
        }
    }

    pub(crate) fn syntax(
        source: &str,
        line: usize,
        column: usize,
        message: impl Into<String>,
    ) -> Self {
        InputError::Syntax {
            source_name: source.to_string(),
            line,
            column,
            message: message.into(),
        }
    }

    /// Converts a TOML error, keeping its line and column.
    pub(crate) fn from_toml(source: &str, text: &str, e: &toml::de::Error) -> Self {
        let (line, column) = match e.span() {
            Some(span) => line_col(text, span.start),
            None => (0, 0),
        };
        InputError::syntax(source, line, column, e.message().to_string())
    }
}

/// 1-based line and column of a byte offset.
pub(crate) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text.as_bytes()[..offset];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let col = offset
        - before
            .iter()
            .rposition(|&b| b == b'\n')
            .map_or(0, |p| p + 1)
        + 1;
    (line, col)
}
