//! Map file formats: parsers and writers that work on bytes, never on files.
//!
//! The shell (a binary) reads the file and hands the bytes over together with a *source name*
//! (normally the path) that every error message carries, so a user can find the broken line.
//! Formats:
//! - [`movingai`]: Moving AI benchmark `.map` grids and their `.scen` scenario lists;
//! - [`asc`]: ESRI ASCII grids of risk-costs (read and write);
//! - [`nav2`]: ROS / Nav2 occupancy maps, YAML plus a PGM or PNG image (read and write);
//! - [`rpm`]: riskplan's own compact, versioned binary format, the only one that carries the
//!   geo-reference, cell size and `r_min` exactly (read and write).
//!
//! All readers return a [`RiskGrid`](crate::RiskGrid) in the grid's convention (row 0 is the
//! top / northern line of the file).

pub mod asc;
pub mod movingai;
pub mod nav2;
pub mod rpm;

use crate::grid::{DEFAULT_R_MIN, GridError};

/// Where in a file something went wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// 1-based line of a text file.
    Line(usize),
    /// 0-based byte offset of a binary file.
    Byte(usize),
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Line(n) => write!(f, "line {n}"),
            Self::Byte(n) => write!(f, "byte {n}"),
        }
    }
}

/// Why a map file could not be read. Every variant names the file, the place in it and the
/// field, so that the message alone tells a user what to fix.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FormatError {
    /// The file ends before all announced data was read.
    #[error("{file}: {at}: truncated file: {field}: {detail}")]
    Truncated {
        file: String,
        at: Location,
        field: String,
        detail: String,
    },
    /// A header line or key is missing, unknown, repeated or malformed.
    #[error("{file}: {at}: bad header: {field}: {detail}")]
    BadHeader {
        file: String,
        at: Location,
        field: String,
        detail: String,
    },
    /// The data does not have the size the header announces.
    #[error("{file}: {at}: wrong dimensions: {field}: {detail}")]
    WrongDimensions {
        file: String,
        at: Location,
        field: String,
        detail: String,
    },
    /// A value that cannot be parsed or lies outside its allowed range.
    #[error("{file}: {at}: bad value {value:?} for {field}: {detail}")]
    BadValue {
        file: String,
        at: Location,
        field: String,
        value: String,
        detail: String,
    },
    /// The image a Nav2 YAML points to could not be fetched or decoded.
    #[error("{file}: {at}: image {image:?}: {detail}")]
    MissingImage {
        file: String,
        at: Location,
        image: String,
        detail: String,
    },
    /// The grid itself was rejected (e.g. a risk-cost out of `[0, 1]`, named by row and column).
    /// The grid error is part of the message, not a `source`: reports that print the chain
    /// (`{:#}` of anyhow) would otherwise say it twice.
    #[error("{file}: {error}")]
    Grid { file: String, error: GridError },
    /// A loader option does not make sense (e.g. a uniform risk outside `(0, 1)`).
    #[error("{file}: invalid option {option}: {detail}")]
    BadOption {
        file: String,
        option: String,
        detail: String,
    },
}

impl FormatError {
    /// The source name (file) the error is about.
    pub fn file(&self) -> &str {
        match self {
            Self::Truncated { file, .. }
            | Self::BadHeader { file, .. }
            | Self::WrongDimensions { file, .. }
            | Self::BadValue { file, .. }
            | Self::MissingImage { file, .. }
            | Self::Grid { file, .. }
            | Self::BadOption { file, .. } => file,
        }
    }
}

/// Options shared by the readers. Each format documents which ones it uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadOptions {
    /// Risk-cost of every flyable cell of a format without risk values (Moving AI `.map`,
    /// free cells of a trinary Nav2 map). In `(0, 1)`.
    pub uniform_risk: f64,
    /// Cell size for formats that have none (Moving AI `.map`: 1 m when `None`).
    pub cell_size_m: Option<f64>,
    /// Floor of flyable risk-costs; `None` takes the file's (`.rpm`) or
    /// [`DEFAULT_R_MIN`], lowered to the uniform risk if that is smaller.
    pub r_min: Option<f64>,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            uniform_risk: 0.5,
            cell_size_m: None,
            r_min: None,
        }
    }
}

impl LoadOptions {
    /// Checks the uniform risk and returns it.
    pub(crate) fn checked_uniform_risk(&self, file: &str) -> Result<f64, FormatError> {
        let r = self.uniform_risk;
        // Cells store f32: a risk just below 1 that rounds to 1 would make every flyable
        // cell no-fly, so it is refused like 1 itself.
        if r.is_finite() && r > 0.0 && r < 1.0 && (r as f32) < 1.0 {
            Ok(r)
        } else {
            Err(FormatError::BadOption {
                file: file.to_string(),
                option: "uniform risk".into(),
                detail: if r < 1.0 && (r as f32) >= 1.0 {
                    format!(
                        "{r} rounds to 1 (no-fly) in the map's 32-bit cells: at most {}",
                        f32::next_down(1.0)
                    )
                } else {
                    format!("{r} must be a number in (0, 1) (1 and above is no-fly)")
                },
            })
        }
    }

    /// The `r_min` to use when the file carries none: the option, else the default lowered
    /// to `lowest` (so a uniform risk below the default is not floored away).
    pub(crate) fn r_min_or_default(&self, lowest: f64) -> f64 {
        self.r_min.unwrap_or(DEFAULT_R_MIN.min(lowest))
    }
}

/// Helpers shared by the text parsers.
pub(crate) mod text {
    use super::{FormatError, Location};

    /// Splits text into lines numbered from 1, without `\n` or `\r\n` terminators.
    pub fn lines(s: &str) -> impl Iterator<Item = (usize, &str)> {
        s.split('\n')
            .enumerate()
            .map(|(i, l)| (i + 1, l.strip_suffix('\r').unwrap_or(l)))
    }

    /// Decodes bytes as UTF-8, naming the line of the first bad byte. A leading byte-order
    /// mark is dropped: editors on Windows write one, and kept it would glue itself to the
    /// first key (`\u{feff}ncols`) and make a valid header look broken.
    pub fn utf8<'a>(bytes: &'a [u8], file: &str) -> Result<&'a str, FormatError> {
        let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
        std::str::from_utf8(bytes).map_err(|e| {
            let ok = &bytes[..e.valid_up_to()];
            let line = ok.iter().filter(|&&b| b == b'\n').count() + 1;
            FormatError::BadValue {
                file: file.to_string(),
                at: Location::Line(line),
                field: "text".into(),
                value: format!("byte 0x{:02x}", bytes[e.valid_up_to()]),
                detail: "the file is not UTF-8 text".into(),
            }
        })
    }

    /// An empty vector for `announced` items of a file of `len` bytes in which every item
    /// takes at least `min_bytes` bytes. The header's count alone is not trusted: a few bytes
    /// announcing billions of cells would otherwise reserve gigabytes (and abort under a
    /// memory limit) before the data proves the file short.
    pub fn reserve<T>(announced: u64, len: usize, min_bytes: usize) -> Vec<T> {
        let fits = len / min_bytes.max(1) + 1;
        Vec::with_capacity(usize::try_from(announced).map_or(fits, |a| a.min(fits)))
    }

    /// Parses a number, naming the field on failure.
    pub fn number<T: std::str::FromStr>(
        s: &str,
        file: &str,
        line: usize,
        field: &str,
        what: &str,
    ) -> Result<T, FormatError> {
        s.parse::<T>().map_err(|_| FormatError::BadValue {
            file: file.to_string(),
            at: Location::Line(line),
            field: field.to_string(),
            value: s.to_string(),
            detail: format!("expected {what}"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_strip_crlf_and_count_from_one() {
        let v: Vec<_> = text::lines("a\r\nb\nc").collect();
        assert_eq!(v, vec![(1, "a"), (2, "b"), (3, "c")]);
    }

    #[test]
    fn grid_error_is_said_once_in_a_chained_report() {
        // Binaries print errors with their source chain (anyhow's `{:#}`); the grid's
        // message is already in the format error's own text, so it must not be its source.
        let e = FormatError::Grid {
            file: "m.rpm".into(),
            error: GridError::BadCellSize(0.0),
        };
        let mut report = e.to_string();
        let mut src = std::error::Error::source(&e);
        while let Some(s) = src {
            report = format!("{report}: {s}");
            src = s.source();
        }
        assert_eq!(
            report,
            "m.rpm: cell size must be a finite positive number of metres, got 0"
        );
    }

    #[test]
    fn utf8_drops_a_leading_byte_order_mark_only() {
        assert_eq!(
            text::utf8(b"\xEF\xBB\xBFncols 3\n", "f.asc").unwrap(),
            "ncols 3\n"
        );
        // Only the first three bytes are a BOM; one later in the text is data.
        assert_eq!(text::utf8(b"a\xEF\xBB\xBF", "f.asc").unwrap(), "a\u{feff}");
        // The line of a bad byte is still counted from the file's start.
        let e = text::utf8(b"\xEF\xBB\xBFok\n\xff", "f.map").unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.map: line 2: bad value \"byte 0xff\" for text: the file is not UTF-8 text"
        );
    }

    #[test]
    fn reserve_is_capped_by_what_the_file_can_hold() {
        // 40 bytes announcing 65536 x 32768 cells: 8 GiB of f32 if the header were trusted.
        let v: Vec<f32> = text::reserve(65536 * 32768, 40, 2);
        assert!(v.capacity() <= 21, "capacity {}", v.capacity());
        let v: Vec<f32> = text::reserve(65536 * 32768, 40, 1);
        assert!(v.capacity() <= 41, "capacity {}", v.capacity());
        // A file long enough for its announced cells gets them all at once.
        let v: Vec<f32> = text::reserve(6, 100, 2);
        assert!(v.capacity() >= 6, "capacity {}", v.capacity());
    }

    #[test]
    fn utf8_error_names_the_line() {
        let e = text::utf8(b"ok\nok\n\xff", "f.map").unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.map: line 3: bad value \"byte 0xff\" for text: the file is not UTF-8 text"
        );
    }
}
