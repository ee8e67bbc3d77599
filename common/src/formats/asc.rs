//! ESRI ASCII grids (`.asc`) of risk-costs.
//!
//! Header keys (any case, any order): `ncols`, `nrows`, `xllcorner` or `xllcenter`,
//! `yllcorner` or `yllcenter`, `cellsize`, all required as the ESRI format has them, and an
//! optional `NODATA_value` (default -9999). Then
//! `nrows` lines of `ncols` values each, separated by spaces or tabs, the first line being
//! the northern row (our row 0). A row must not wrap over lines nor share one: ArcGIS and
//! GDAL write one row per line, and a wrong line length is the only sign of a header that
//! does not fit its data (4 lines of 5 values would read as 5 rows of 4). Blank lines are
//! skipped. Values are risk-costs in `[0, 1]`; exactly 1 and NODATA are no-fly, and a value
//! below 1 stays flyable even where `f32` has no room for it below 1.
//!
//! The lower-left coordinates are in the file's own projected CRS, which an `.asc` does not
//! name, so they are kept as metadata ([`AscGrid::xll_corner`]) and the grid gets no WGS84
//! geo-reference; use the `.rpm` format to carry one.

use std::fmt::Write as _;

use crate::grid::{DEFAULT_R_MIN, NO_FLY, RiskGrid};

use super::text::{self, lines, number};
use super::{FormatError, LoadOptions, Location};

/// NODATA written by [`write`] and assumed when a file has no `NODATA_value`.
pub const DEFAULT_NODATA: f64 = -9999.0;

/// The highest flyable risk-cost an `f32` grid can hold: the largest `f32` below [`NO_FLY`].
const MAX_FLYABLE: f32 = NO_FLY.next_down();

/// A parsed `.asc`: the grid plus the header values it cannot hold.
#[derive(Debug, Clone, PartialEq)]
pub struct AscGrid {
    pub grid: RiskGrid,
    /// X of the lower-left corner of the lower-left cell, in the file's CRS.
    pub xll_corner: f64,
    /// Y of the lower-left corner of the lower-left cell, in the file's CRS.
    pub yll_corner: f64,
    pub nodata: f64,
}

#[derive(Default)]
struct Header {
    ncols: Option<(u32, usize)>,
    nrows: Option<(u32, usize)>,
    xll: Option<(f64, bool)>,
    yll: Option<(f64, bool)>,
    cellsize: Option<f64>,
    nodata: Option<(f64, String)>,
}

/// Parses an `.asc`. Uses `r_min` (default [`DEFAULT_R_MIN`]); the cell size is the file's.
pub fn parse(bytes: &[u8], file: &str, opts: &LoadOptions) -> Result<AscGrid, FormatError> {
    let s = text::utf8(bytes, file)?;
    let bad_header = |line: usize, field: &str, detail: String| FormatError::BadHeader {
        file: file.to_string(),
        at: Location::Line(line),
        field: field.to_string(),
        detail,
    };
    let mut h = Header::default();
    let mut all = lines(s).peekable();
    let mut last_header_line = 0;
    while let Some(&(n, l)) = all.peek() {
        let t = l.trim();
        if t.is_empty() {
            all.next();
            continue;
        }
        let mut p = t.split_whitespace();
        let key_raw = p.next().unwrap_or_default();
        // The header ends at the first line that starts with a number.
        if key_raw.parse::<f64>().is_ok() {
            break;
        }
        all.next();
        last_header_line = n;
        let key = key_raw.to_ascii_lowercase();
        let Some(v) = p.next() else {
            return Err(bad_header(n, &key, "has no value".into()));
        };
        if p.next().is_some() {
            return Err(bad_header(
                n,
                &key,
                format!("expected `{key} VALUE`, got {t:?}"),
            ));
        }
        let dup = |set: bool| {
            if set {
                Err(bad_header(n, &key, "repeated".into()))
            } else {
                Ok(())
            }
        };
        let float = |field: &str| -> Result<f64, FormatError> {
            let x: f64 = number(v, file, n, field, "a number")?;
            if x.is_finite() {
                Ok(x)
            } else {
                Err(FormatError::BadValue {
                    file: file.to_string(),
                    at: Location::Line(n),
                    field: field.to_string(),
                    value: v.to_string(),
                    detail: "must be finite".into(),
                })
            }
        };
        match key.as_str() {
            "ncols" | "nrows" => {
                let d: u32 = number(v, file, n, &key, "a positive whole number")?;
                if d == 0 {
                    return Err(FormatError::BadValue {
                        file: file.to_string(),
                        at: Location::Line(n),
                        field: key.clone(),
                        value: v.to_string(),
                        detail: "must be at least 1".into(),
                    });
                }
                let slot = if key == "ncols" {
                    &mut h.ncols
                } else {
                    &mut h.nrows
                };
                dup(slot.is_some())?;
                *slot = Some((d, n));
            }
            "xllcorner" | "xllcenter" => {
                dup(h.xll.is_some())?;
                h.xll = Some((float(&key)?, key.ends_with("center")));
            }
            "yllcorner" | "yllcenter" => {
                dup(h.yll.is_some())?;
                h.yll = Some((float(&key)?, key.ends_with("center")));
            }
            "cellsize" => {
                dup(h.cellsize.is_some())?;
                let c = float("cellsize")?;
                if c <= 0.0 {
                    return Err(FormatError::BadValue {
                        file: file.to_string(),
                        at: Location::Line(n),
                        field: "cellsize".into(),
                        value: v.to_string(),
                        detail: "must be a positive number of metres".into(),
                    });
                }
                h.cellsize = Some(c);
            }
            "nodata_value" => {
                dup(h.nodata.is_some())?;
                h.nodata = Some((float("NODATA_value")?, v.to_string()));
            }
            "dx" | "dy" => {
                return Err(bad_header(
                    n,
                    &key,
                    "non-square cells are not supported: use one `cellsize`".into(),
                ));
            }
            _ => {
                return Err(bad_header(
                    n,
                    key_raw,
                    "unknown key: expected ncols, nrows, xllcorner/xllcenter, yllcorner/yllcenter, cellsize or NODATA_value".into(),
                ));
            }
        }
    }
    let end = last_header_line.max(1);
    let (ncols, _) = h
        .ncols
        .ok_or_else(|| bad_header(end, "ncols", "missing".into()))?;
    let (nrows, _) = h
        .nrows
        .ok_or_else(|| bad_header(end, "nrows", "missing".into()))?;
    // The ESRI format requires the lower-left corner: a missing one is a broken file, not
    // a map at the CRS origin.
    let (xll, x_center) = h
        .xll
        .ok_or_else(|| bad_header(end, "xllcorner", "missing (or xllcenter)".into()))?;
    let (yll, y_center) = h
        .yll
        .ok_or_else(|| bad_header(end, "yllcorner", "missing (or yllcenter)".into()))?;
    let cellsize = h
        .cellsize
        .ok_or_else(|| bad_header(end, "cellsize", "missing".into()))?;
    let total = ncols as u64 * nrows as u64;
    if total > 1 << 31 {
        return Err(bad_header(
            end,
            "ncols x nrows",
            format!("{ncols} x {nrows} is too large"),
        ));
    }
    let corner = |v: f64, center: bool| if center { v - 0.5 * cellsize } else { v };
    let (nodata, nodata_text) = h
        .nodata
        .unwrap_or((DEFAULT_NODATA, DEFAULT_NODATA.to_string()));

    // A value takes at least two bytes of the file: itself and a separator.
    let mut values: Vec<f32> = text::reserve(total, s.len(), 2);
    let mut rows = 0u32;
    let mut last_line = end;
    for (n, l) in all {
        last_line = n;
        // One grid row per line, as ArcGIS and GDAL write them: a line of the wrong length
        // is a broken file, and reading the values as one stream would load it as a
        // scrambled grid without a word.
        let got = l.split_whitespace().count();
        if got == 0 {
            continue;
        }
        if rows == nrows {
            return Err(FormatError::WrongDimensions {
                file: file.to_string(),
                at: Location::Line(n),
                field: "nrows x ncols".into(),
                detail: format!(
                    "more than the {nrows} x {ncols} = {total} values the header announces"
                ),
            });
        }
        if got != ncols as usize {
            return Err(FormatError::WrongDimensions {
                file: file.to_string(),
                at: Location::Line(n),
                field: format!("row {rows}"),
                detail: format!(
                    "{got} {}, the header says ncols {ncols} (one row per line)",
                    if got == 1 { "value" } else { "values" }
                ),
            });
        }
        for (col, tok) in l.split_whitespace().enumerate() {
            let field = format!("row {rows}, column {col}");
            if tok == nodata_text {
                values.push(NO_FLY);
                continue;
            }
            let x: f64 = number(tok, file, n, &field, "a risk-cost in [0, 1] or NODATA")?;
            if x == nodata {
                values.push(NO_FLY);
            } else if (0.0..1.0).contains(&x) {
                // Decided in f64: a value just below 1 (0.99999999) rounds to 1.0 in f32,
                // the no-fly mark, and would turn a flyable cell into an obstacle.
                values.push((x as f32).min(MAX_FLYABLE));
            } else if x == 1.0 {
                values.push(NO_FLY);
            } else {
                return Err(FormatError::BadValue {
                    file: file.to_string(),
                    at: Location::Line(n),
                    field,
                    value: tok.to_string(),
                    detail: format!("a risk-cost must be in [0, 1] (or NODATA {nodata_text})"),
                });
            }
        }
        rows += 1;
    }
    if rows < nrows {
        return Err(FormatError::Truncated {
            file: file.to_string(),
            at: Location::Line(last_line),
            field: format!("row {rows}, column 0"),
            detail: format!(
                "{} values, the header announces {nrows} x {ncols} = {total}",
                values.len()
            ),
        });
    }
    let r_min = opts.r_min.unwrap_or(DEFAULT_R_MIN);
    let grid =
        RiskGrid::new(ncols, nrows, cellsize, r_min, values).map_err(|e| FormatError::Grid {
            file: file.to_string(),
            error: e,
        })?;
    Ok(AscGrid {
        grid,
        xll_corner: corner(xll, x_center),
        yll_corner: corner(yll, y_center),
        nodata,
    })
}

/// Writes `grid` as an `.asc` with the given lower-left corner. No-fly cells become NODATA
/// ([`DEFAULT_NODATA`]); flyable values are written in the shortest form that reads back to
/// the same `f32`, so [`parse`] returns the same grid.
pub fn write(grid: &RiskGrid, xll_corner: f64, yll_corner: f64) -> String {
    let w = grid.width() as usize;
    let mut s = String::with_capacity(grid.len() * 6 + 128);
    let _ = writeln!(s, "ncols {}", grid.width());
    let _ = writeln!(s, "nrows {}", grid.height());
    let _ = writeln!(s, "xllcorner {xll_corner}");
    let _ = writeln!(s, "yllcorner {yll_corner}");
    let _ = writeln!(s, "cellsize {}", grid.cell_size_m());
    let _ = writeln!(s, "NODATA_value {DEFAULT_NODATA}");
    for row in grid.values().chunks(w) {
        for (i, &v) in row.iter().enumerate() {
            if i > 0 {
                s.push(' ');
            }
            if v >= NO_FLY {
                let _ = write!(s, "{DEFAULT_NODATA}");
            } else {
                let _ = write!(s, "{v}");
            }
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Cell;

    #[test]
    fn first_row_is_north_and_nodata_is_no_fly() {
        let a = "NCOLS 2\nnrows 2\nXLLCENTER 10\nyllcorner 20\ncellsize 5\nnodata_value -1\n0.2 -1\n0.3 1\n";
        let g = parse(a.as_bytes(), "t.asc", &LoadOptions::default()).unwrap();
        assert_eq!(g.xll_corner, 7.5);
        assert_eq!(g.yll_corner, 20.0);
        assert_eq!(g.grid.cell_size_m(), 5.0);
        assert_eq!(g.grid.risk(Cell::new(0, 0)), 0.2f32 as f64);
        assert!(g.grid.is_no_fly(Cell::new(1, 0)));
        assert!(g.grid.is_no_fly(Cell::new(1, 1)));
        // Row 0 is north: its centre has the larger world y.
        assert!(g.grid.cell_center(Cell::new(0, 0)).y_m > g.grid.cell_center(Cell::new(0, 1)).y_m);
    }

    #[test]
    fn a_value_below_one_stays_flyable() {
        // 0.99999999 rounds to 1.0 in f32; 0.99999997 to the largest f32 below 1.
        let a = "ncols 4\nnrows 1\nxllcorner 0\nyllcorner 0\ncellsize 1\n0.99999999 0.99999997 0.9999999999999999 1\n";
        let g = parse(a.as_bytes(), "t.asc", &LoadOptions::default()).unwrap();
        let below_one = 0.99999994f32;
        assert_eq!(MAX_FLYABLE, below_one);
        assert_eq!(g.grid.values(), &[below_one, below_one, below_one, NO_FLY]);
        assert_eq!(g.grid.no_fly_count(), 1);
    }
}
