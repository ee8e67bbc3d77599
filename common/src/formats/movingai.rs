//! Moving AI benchmark grids (Sturtevant 2012): `.map` files and `.scen` scenario lists.
//!
//! `.map`: a header `type octile`, `height H`, `width W`, `map` (key lines in any order
//! before `map`), then H lines of W characters; `(0, 0)` is the upper-left character, the
//! same convention as our cells. `.`, `G` and `S` are flyable with one uniform risk-cost;
//! every other character (`@`, `O`, `T`, `W`, ...) is no-fly. The benchmark's water `W` is
//! "traversable but not from terrain", a rule our planner has no notion of, so it is no-fly.
//!
//! `.scen`: a `version 1` (or `version 1.0`) line, then one problem per line with 9 fields
//! separated by tabs or spaces: bucket, map, map width, map height, start x, start y,
//! goal x, goal y, optimal length. The optimal lengths assume 8-connected moves of cost 1
//! and sqrt(2) without corner cutting, our planner's rules.
//!
//! Both accept LF and CRLF line endings.

use crate::grid::{Cell, NO_FLY, RiskGrid};

use super::text::{self, lines, number};
use super::{FormatError, LoadOptions, Location};

/// True for the characters the benchmark treats as passable ground.
pub fn is_flyable_char(c: char) -> bool {
    matches!(c, '.' | 'G' | 'S')
}

/// Parses a `.map`. Uses `uniform_risk`, `cell_size_m` (1 m when `None`) and `r_min`.
pub fn parse_map(bytes: &[u8], file: &str, opts: &LoadOptions) -> Result<RiskGrid, FormatError> {
    let risk = opts.checked_uniform_risk(file)?;
    let cell_size = opts.cell_size_m.unwrap_or(1.0);
    let s = text::utf8(bytes, file)?;
    let mut it = lines(s);

    let bad_header = |line: usize, field: &str, detail: String| FormatError::BadHeader {
        file: file.to_string(),
        at: Location::Line(line),
        field: field.to_string(),
        detail,
    };

    let mut kind: Option<String> = None;
    let mut height: Option<u32> = None;
    let mut width: Option<u32> = None;
    let mut last_line = 0;
    let mut saw_map = false;
    for (n, l) in it.by_ref() {
        last_line = n;
        let t = l.trim();
        if t.is_empty() {
            continue;
        }
        let mut parts = t.split_whitespace();
        let key = parts.next().unwrap_or_default().to_ascii_lowercase();
        let value = parts.next();
        if parts.next().is_some() {
            return Err(bad_header(
                n,
                &key,
                format!("expected `{key} VALUE`, got {t:?}"),
            ));
        }
        match (key.as_str(), value) {
            ("map", None) => {
                saw_map = true;
                break;
            }
            ("type", Some(v)) => {
                if kind.replace(v.to_string()).is_some() {
                    return Err(bad_header(n, "type", "repeated".into()));
                }
                if !v.eq_ignore_ascii_case("octile") {
                    return Err(bad_header(
                        n,
                        "type",
                        format!("{v:?} is not supported (only `octile`)"),
                    ));
                }
            }
            ("height", Some(v)) | ("width", Some(v)) => {
                let d: u32 = number(v, file, n, &key, "a positive whole number of cells")?;
                if d == 0 {
                    return Err(FormatError::BadValue {
                        file: file.to_string(),
                        at: Location::Line(n),
                        field: key.clone(),
                        value: v.to_string(),
                        detail: "must be at least 1".into(),
                    });
                }
                let slot = if key == "height" {
                    &mut height
                } else {
                    &mut width
                };
                if slot.replace(d).is_some() {
                    return Err(bad_header(n, &key, "repeated".into()));
                }
            }
            // A known key alone is a value left out, not a stray line.
            ("type" | "height" | "width", None) => {
                return Err(bad_header(n, &key, "has no value".into()));
            }
            _ => {
                return Err(bad_header(
                    n,
                    &key,
                    format!(
                        "unexpected line {t:?}: expected `type octile`, `height H`, `width W` or `map`"
                    ),
                ));
            }
        }
    }
    if !saw_map {
        return Err(FormatError::Truncated {
            file: file.to_string(),
            at: Location::Line(last_line.max(1)),
            field: "map".into(),
            detail: "the header never reaches the `map` line".into(),
        });
    }
    let map_line = last_line;
    if kind.is_none() {
        return Err(bad_header(map_line, "type", "missing `type octile`".into()));
    }
    let height = height.ok_or_else(|| bad_header(map_line, "height", "missing".into()))?;
    let width = width.ok_or_else(|| bad_header(map_line, "width", "missing".into()))?;
    let cells = width as u64 * height as u64;
    if cells > 1 << 31 {
        return Err(bad_header(
            map_line,
            "width x height",
            format!("{width} x {height} is too large"),
        ));
    }

    let total_lines = s.split('\n').count();
    // A cell takes at least one byte of the file.
    let mut values = text::reserve(cells, s.len(), 1);
    let mut rows = 0u32;
    let mut last = map_line;
    for (n, l) in it {
        last = n;
        if rows == height {
            if l.trim().is_empty() {
                continue;
            }
            return Err(FormatError::WrongDimensions {
                file: file.to_string(),
                at: Location::Line(n),
                field: "height".into(),
                detail: format!("more than the {height} rows the header announces"),
            });
        }
        let got = l.chars().count();
        if got != width as usize {
            // A final empty line is the usual end of file, not a short row.
            if l.is_empty() && n == total_lines {
                break;
            }
            return Err(FormatError::WrongDimensions {
                file: file.to_string(),
                at: Location::Line(n),
                field: format!("row {rows}"),
                detail: format!("{got} characters, the header says width {width}"),
            });
        }
        values.extend(l.chars().map(|c| {
            if is_flyable_char(c) {
                risk as f32
            } else {
                NO_FLY
            }
        }));
        rows += 1;
    }
    if rows < height {
        return Err(FormatError::Truncated {
            file: file.to_string(),
            at: Location::Line(last),
            field: "height".into(),
            detail: format!("{rows} rows, the header says height {height}"),
        });
    }
    let r_min = opts.r_min_or_default(risk);
    RiskGrid::new(width, height, cell_size, r_min, values).map_err(|e| FormatError::Grid {
        file: file.to_string(),
        error: e,
    })
}

/// One benchmark problem of a `.scen` file.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// 1-based line in the `.scen` file.
    pub line: usize,
    pub bucket: u32,
    /// The map column as written (sometimes a path such as `maps/dao/arena.map`).
    pub map: String,
    pub map_width: u32,
    pub map_height: u32,
    pub start: Cell,
    pub goal: Cell,
    pub optimal_length: f64,
    /// The optimal length exactly as printed, to know its precision.
    pub optimal_text: String,
}

impl Scenario {
    /// The map column's file name (without directories), to match it against a map file.
    pub fn map_basename(&self) -> &str {
        self.map.rsplit(['/', '\\']).next().unwrap_or(&self.map)
    }

    /// One unit of the last digit printed for the optimal length (`3.41421` -> 1e-5,
    /// `12` -> 1, `1.5e2` -> 10).
    pub fn printed_unit(&self) -> f64 {
        printed_unit(&self.optimal_text)
    }
}

/// One unit of the last digit of a printed decimal number.
pub fn printed_unit(s: &str) -> f64 {
    let s = s.trim();
    let (mantissa, exp) = match s.find(['e', 'E']) {
        Some(i) => (&s[..i], s[i + 1..].parse::<i32>().unwrap_or(0)),
        None => (s, 0),
    };
    let decimals = mantissa.find('.').map_or(0, |i| mantissa.len() - i - 1) as i32;
    10f64.powi(exp - decimals)
}

/// Parses a `.scen` file (`version 1` or `version 1.0` header; tabs or spaces; LF or CRLF;
/// blank lines skipped).
pub fn parse_scen(bytes: &[u8], file: &str) -> Result<Vec<Scenario>, FormatError> {
    let s = text::utf8(bytes, file)?;
    let mut out = Vec::new();
    let mut saw_version = false;
    for (n, l) in lines(s) {
        let t = l.trim();
        if t.is_empty() {
            continue;
        }
        if !saw_version {
            let mut p = t.split_whitespace();
            let key = p.next().unwrap_or_default();
            let v = p.next();
            let ok = key.eq_ignore_ascii_case("version")
                && p.next().is_none()
                && v.and_then(|v| v.parse::<f64>().ok())
                    .is_some_and(|v| (1.0..2.0).contains(&v));
            if !ok {
                return Err(FormatError::BadHeader {
                    file: file.to_string(),
                    at: Location::Line(n),
                    field: "version".into(),
                    detail: format!("expected `version 1` or `version 1.0`, got {t:?}"),
                });
            }
            saw_version = true;
            continue;
        }
        // Tab-separated when tabs are present (a map path may then hold spaces), else any
        // run of whitespace.
        let fields: Vec<&str> = if t.contains('\t') {
            t.split('\t')
                .map(str::trim)
                .filter(|f| !f.is_empty())
                .collect()
        } else {
            t.split_whitespace().collect()
        };
        if fields.len() != 9 {
            return Err(FormatError::WrongDimensions {
                file: file.to_string(),
                at: Location::Line(n),
                field: "fields".into(),
                detail: format!(
                    "{} fields, expected 9 (bucket, map, width, height, start x, start y, goal x, goal y, optimal length)",
                    fields.len()
                ),
            });
        }
        let u = |i: usize, name: &str| number::<u32>(fields[i], file, n, name, "a whole number");
        let optimal_length: f64 = number(fields[8], file, n, "optimal length", "a number")?;
        if !(optimal_length.is_finite() && optimal_length >= 0.0) {
            return Err(FormatError::BadValue {
                file: file.to_string(),
                at: Location::Line(n),
                field: "optimal length".into(),
                value: fields[8].to_string(),
                detail: "must be a finite number >= 0".into(),
            });
        }
        let sc = Scenario {
            line: n,
            bucket: u(0, "bucket")?,
            map: fields[1].to_string(),
            map_width: u(2, "map width")?,
            map_height: u(3, "map height")?,
            start: Cell::new(u(4, "start x")?, u(5, "start y")?),
            goal: Cell::new(u(6, "goal x")?, u(7, "goal y")?),
            optimal_length,
            optimal_text: fields[8].to_string(),
        };
        for (c, what) in [(sc.start, "start"), (sc.goal, "goal")] {
            if c.x >= sc.map_width || c.y >= sc.map_height {
                return Err(FormatError::BadValue {
                    file: file.to_string(),
                    at: Location::Line(n),
                    field: what.into(),
                    value: c.to_string(),
                    detail: format!(
                        "outside the {} x {} map the line names",
                        sc.map_width, sc.map_height
                    ),
                });
            }
        }
        out.push(sc);
    }
    if !saw_version {
        return Err(FormatError::Truncated {
            file: file.to_string(),
            at: Location::Line(1),
            field: "version".into(),
            detail: "empty file, expected a `version 1` line".into(),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn printed_units() {
        assert_eq!(printed_unit("3.41421"), 1e-5);
        assert_eq!(printed_unit("1.00000000"), 1e-8);
        assert_eq!(printed_unit("12"), 1.0);
        assert_eq!(printed_unit("1.5e2"), 10.0);
    }

    #[test]
    fn small_map_in_any_header_order() {
        let m = "type octile\nwidth 3\nheight 2\nmap\n.@G\nTS.\n";
        let g = parse_map(m.as_bytes(), "t.map", &LoadOptions::default()).unwrap();
        assert_eq!((g.width(), g.height()), (3, 2));
        assert!(g.is_no_fly(Cell::new(1, 0)));
        assert!(g.is_no_fly(Cell::new(0, 1)));
        assert_eq!(g.risk(Cell::new(2, 0)), 0.5);
        assert_eq!(g.risk(Cell::new(1, 1)), 0.5);
        assert_eq!(g.cell_size_m(), 1.0);
    }
}
