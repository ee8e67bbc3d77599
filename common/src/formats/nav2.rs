//! ROS / Nav2 occupancy maps: a small YAML file plus a PGM (P2 or P5) or PNG image.
//!
//! YAML keys (Nav2 `map_io`): `image` (relative to the YAML), `resolution` (m per pixel),
//! `origin` (`[x, y, yaw]` of the lower-left pixel, exactly 3 numbers), `negate` (0/1 or
//! bool, default 0), `occupied_thresh`, `free_thresh`, `mode` (`trinary` by default,
//! `scale` or `raw`). Unknown keys are ignored, as Nav2 does, but each one is reported in
//! [`Nav2Meta::warnings`] (with the known key it likely misspells). riskplan adds optional
//! `geo_lat_deg`, `geo_lon_deg`, `geo_height_m` (the WGS84 position of the lower-left corner),
//! which Nav2 ignores. The YAML is parsed by hand: Nav2 map files are flat `key: value`
//! lines, and a full YAML library would be a large dependency for seven keys.
//!
//! Pixel decoding follows Nav2: grey `g = x / maxval` (mean of the channels for colour
//! images), occupancy `p = 1 - g` (or `g` with `negate`), row 0 of the image is the northern
//! row (our row 0). Then, per mode:
//! - `trinary`: `p >= occupied_thresh` is no-fly, `p <= free_thresh` is free (the uniform
//!   risk of [`LoadOptions`]), anything in between is *unknown*, which we treat as no-fly;
//! - `scale`: occupied is no-fly, free gets risk 0 (floored to `r_min`), in between the risk
//!   is `(p - free) / (occupied - free)` (Nav2 rounds that to a percentage; we keep it);
//! - `raw`: the pixel value is a percentage, 100 and above (unknown) no-fly.
//!
//! Pixels with alpha below the maximum are unknown, hence no-fly, in every mode.
//!
//! [`write`] produces the scale-mode risk-map recipe: `occupied_thresh 1.0`,
//! `free_thresh 0.0`, grey = `round(255 (1 - risk))`, no-fly black; 8-bit grey quantises the
//! risk to 1/255, so the `.rpm` format remains the exact one.

use std::fmt::Write as _;

use crate::geo::GeoRef;
use crate::grid::{DEFAULT_R_MIN, NO_FLY, RiskGrid};

use super::text::{self, lines};
use super::{FormatError, LoadOptions, Location};

/// How pixel values become risk-costs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    #[default]
    Trinary,
    Scale,
    Raw,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Trinary => "trinary",
            Self::Scale => "scale",
            Self::Raw => "raw",
        }
    }
}

/// The contents of a Nav2 map YAML.
#[derive(Debug, Clone, PartialEq)]
pub struct Nav2Meta {
    pub image: String,
    pub resolution: f64,
    /// `[x, y, yaw]` of the lower-left pixel in the map frame.
    pub origin: [f64; 3],
    pub negate: bool,
    pub occupied_thresh: f64,
    pub free_thresh: f64,
    pub mode: Mode,
    pub geo: Option<GeoRef>,
    /// Line of the `image` key, for messages about the image.
    pub image_line: usize,
    /// One message per unknown key, naming the file, the line and the key, and the known key
    /// it most likely misspells. Nav2 ignores unknown keys, so they are no error, but a
    /// misspelled `mode` or `negate` silently gives a different map: the shell logs these.
    pub warnings: Vec<String>,
}

/// A loaded Nav2 map.
#[derive(Debug, Clone, PartialEq)]
pub struct Nav2Map {
    pub grid: RiskGrid,
    pub meta: Nav2Meta,
}

/// A decoded image: normalised grey in `[0, 1]`, raw sample, opacity.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    /// Row-major from the top row.
    pub grey: Vec<f64>,
    /// The grey sample as stored (for `raw` mode).
    pub raw: Vec<u16>,
    pub opaque: Vec<bool>,
}

/// The keys [`parse_yaml`] reads: Nav2's own and riskplan's `geo_*`.
const KNOWN_KEYS: [&str; 10] = [
    "image",
    "resolution",
    "origin",
    "negate",
    "occupied_thresh",
    "free_thresh",
    "mode",
    "geo_lat_deg",
    "geo_lon_deg",
    "geo_height_m",
];

/// The warning for an unknown `key` on `line`, with the known key it most likely misspells:
/// the nearest within two edits (case aside), else one it begins or that begins it
/// (`origin_x`, `occupied`), so that a truncated or extended key is caught too.
fn unknown_key_warning(file: &str, line: usize, key: &str) -> String {
    let mut w =
        format!("{file}: line {line}: unknown key `{key}` is ignored (Nav2 ignores it too)");
    if let Some(k) = likely_key(key) {
        let _ = write!(w, "; did you mean `{k}`?");
    }
    w
}

/// The known key that `key` most likely misspells (see [`unknown_key_warning`]).
fn likely_key(key: &str) -> Option<&'static str> {
    let lower = key.to_ascii_lowercase();
    let score = |known: &str| {
        let d = edit_distance(&lower, known);
        if d <= 2 {
            Some(d)
        } else if lower.len() >= 4 && (lower.starts_with(known) || known.starts_with(&lower)) {
            Some(3)
        } else {
            None
        }
    };
    KNOWN_KEYS
        .iter()
        .filter_map(|&k| score(k).map(|s| (s, k)))
        .min_by_key(|&(s, _)| s)
        .map(|(_, k)| k)
}

/// Levenshtein distance over characters.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diag = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let up = row[j + 1];
            row[j + 1] = (diag + usize::from(ca != cb)).min(up + 1).min(row[j] + 1);
            diag = up;
        }
    }
    row[b.len()]
}

/// Strips a `#` comment that is not inside quotes.
fn strip_comment(l: &str) -> &str {
    let mut quote: Option<char> = None;
    let mut prev_space = true;
    for (i, c) in l.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == '#' && prev_space => return &l[..i],
            None => {}
        }
        prev_space = c.is_whitespace();
    }
    l
}

fn unquote(v: &str) -> &str {
    let b = v.as_bytes();
    if b.len() >= 2 && (b[0] == b'"' || b[0] == b'\'') && b[b.len() - 1] == b[0] {
        &v[1..v.len() - 1]
    } else {
        v
    }
}

/// Parses the YAML part only.
pub fn parse_yaml(bytes: &[u8], file: &str) -> Result<Nav2Meta, FormatError> {
    let s = text::utf8(bytes, file)?;
    let bad_header = |line: usize, field: &str, detail: String| FormatError::BadHeader {
        file: file.to_string(),
        at: Location::Line(line),
        field: field.to_string(),
        detail,
    };
    let bad_value = |line: usize, field: &str, value: &str, detail: &str| FormatError::BadValue {
        file: file.to_string(),
        at: Location::Line(line),
        field: field.to_string(),
        value: value.to_string(),
        detail: detail.to_string(),
    };
    let mut seen: Vec<(String, usize, String)> = Vec::new();
    let mut last = 1;
    for (n, raw) in lines(s) {
        last = n;
        let l = strip_comment(raw);
        if l.trim().is_empty() || l.trim() == "---" {
            continue;
        }
        if l.starts_with([' ', '\t']) {
            return Err(bad_header(
                n,
                l.trim(),
                "indented (nested) YAML is not supported: Nav2 map files are flat `key: value` lines".into(),
            ));
        }
        let Some((k, v)) = l.split_once(':') else {
            return Err(bad_header(n, l.trim(), "expected `key: value`".into()));
        };
        let key = k.trim().to_string();
        if let Some((_, first, _)) = seen.iter().find(|(s, _, _)| *s == key) {
            return Err(bad_header(
                n,
                &key,
                format!("repeated (first on line {first})"),
            ));
        }
        seen.push((key, n, v.trim().to_string()));
    }
    let get = |k: &str| {
        seen.iter()
            .find(|(s, _, _)| s == k)
            .map(|(_, n, v)| (*n, v.as_str()))
    };
    // A missing key that an unknown key of the file misspells is named with it: `resolutoin`
    // on line 3 is the likelier fault than a file without a resolution.
    let required = |k: &str| {
        get(k).ok_or_else(|| {
            let typo = seen
                .iter()
                .filter(|(s, _, _)| !KNOWN_KEYS.contains(&s.as_str()))
                .find(|(s, _, _)| likely_key(s) == Some(k));
            let detail = match typo {
                Some((s, n, _)) => format!("missing (line {n} has `{s}`: a misspelling?)"),
                None => "missing".into(),
            };
            bad_header(last, k, detail)
        })
    };
    let float = |k: &str, n: usize, v: &str| -> Result<f64, FormatError> {
        match unquote(v).parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(x),
            _ => Err(bad_value(n, k, v, "expected a finite number")),
        }
    };

    let (image_line, image) = required("image")?;
    let image = unquote(image).to_string();
    if image.is_empty() {
        return Err(bad_value(image_line, "image", "", "empty image path"));
    }
    let (n, v) = required("resolution")?;
    let resolution = float("resolution", n, v)?;
    if resolution <= 0.0 {
        return Err(bad_value(
            n,
            "resolution",
            v,
            "must be a positive number of metres per pixel",
        ));
    }
    let (n, v) = required("origin")?;
    let inner = v
        .strip_prefix('[')
        .and_then(|r| r.strip_suffix(']'))
        .ok_or_else(|| bad_value(n, "origin", v, "expected a list `[x, y, yaw]`"))?;
    let parts: Vec<&str> = inner.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(FormatError::WrongDimensions {
            file: file.to_string(),
            at: Location::Line(n),
            field: "origin".into(),
            detail: format!("{} elements, expected exactly 3 (x, y, yaw)", parts.len()),
        });
    }
    let mut origin = [0.0; 3];
    for (o, p) in origin.iter_mut().zip(&parts) {
        *o = float("origin", n, p)?;
    }
    let negate = match get("negate") {
        None => false,
        Some((n, v)) => match unquote(v).to_ascii_lowercase().as_str() {
            "0" | "false" => false,
            "1" | "true" => true,
            _ => return Err(bad_value(n, "negate", v, "expected 0, 1, true or false")),
        },
    };
    let (n_occ, v) = required("occupied_thresh")?;
    let occupied_thresh = float("occupied_thresh", n_occ, v)?;
    let (n_free, v) = required("free_thresh")?;
    let free_thresh = float("free_thresh", n_free, v)?;
    for (k, n, x) in [
        ("occupied_thresh", n_occ, occupied_thresh),
        ("free_thresh", n_free, free_thresh),
    ] {
        if !(0.0..=1.0).contains(&x) {
            return Err(bad_value(
                n,
                k,
                &x.to_string(),
                "a threshold must be in [0, 1]",
            ));
        }
    }
    if free_thresh >= occupied_thresh {
        return Err(bad_value(
            n_free,
            "free_thresh",
            &free_thresh.to_string(),
            &format!("must be below occupied_thresh {occupied_thresh}"),
        ));
    }
    let mode = match get("mode") {
        None => Mode::Trinary,
        Some((n, v)) => match unquote(v) {
            "trinary" => Mode::Trinary,
            "scale" => Mode::Scale,
            "raw" => Mode::Raw,
            _ => return Err(bad_value(n, "mode", v, "expected trinary, scale or raw")),
        },
    };
    let geo = match (get("geo_lat_deg"), get("geo_lon_deg")) {
        (None, None) => None,
        (Some((n, lat)), Some((m, lon))) => {
            let lat_deg = float("geo_lat_deg", n, lat)?;
            let lon_deg = float("geo_lon_deg", m, lon)?;
            if lat_deg.abs() > 90.0 {
                return Err(bad_value(
                    n,
                    "geo_lat_deg",
                    lat,
                    "latitude must be in [-90, 90]",
                ));
            }
            if lon_deg.abs() > 180.0 {
                return Err(bad_value(
                    m,
                    "geo_lon_deg",
                    lon,
                    "longitude must be in [-180, 180]",
                ));
            }
            let height_m = match get("geo_height_m") {
                Some((k, h)) => float("geo_height_m", k, h)?,
                None => 0.0,
            };
            Some(GeoRef {
                lat_deg,
                lon_deg,
                height_m,
            })
        }
        (Some(_), None) => {
            return Err(bad_header(
                last,
                "geo_lon_deg",
                "missing (geo_lat_deg is given)".into(),
            ));
        }
        (None, Some(_)) => {
            return Err(bad_header(
                last,
                "geo_lat_deg",
                "missing (geo_lon_deg is given)".into(),
            ));
        }
    };
    let warnings = seen
        .iter()
        .filter(|(k, _, _)| !KNOWN_KEYS.contains(&k.as_str()))
        .map(|(k, n, _)| unknown_key_warning(file, *n, k))
        .collect();
    Ok(Nav2Meta {
        image,
        resolution,
        origin,
        negate,
        occupied_thresh,
        free_thresh,
        mode,
        geo,
        image_line,
        warnings,
    })
}

/// Loads a Nav2 map. `fetch_image` gets the YAML's `image` value and returns the image's
/// bytes (the shell resolves it against the YAML's directory). Uses `uniform_risk` (free
/// cells of trinary maps) and `r_min`; the cell size is the YAML's `resolution`. An image
/// that cannot be fetched or decoded is a [`FormatError::MissingImage`] naming the YAML file
/// and the line of its `image` key.
pub fn parse<F>(
    yaml: &[u8],
    file: &str,
    opts: &LoadOptions,
    fetch_image: F,
) -> Result<Nav2Map, FormatError>
where
    F: FnOnce(&str) -> Result<Vec<u8>, String>,
{
    let meta = parse_yaml(yaml, file)?;
    let uniform = opts.checked_uniform_risk(file)?;
    let missing = |detail: String| FormatError::MissingImage {
        file: file.to_string(),
        at: Location::Line(meta.image_line),
        image: meta.image.clone(),
        detail,
    };
    let bytes = fetch_image(&meta.image).map_err(&missing)?;
    // A user opens the YAML first: a decoding error names it and the `image` line, then the
    // place in the image (the image error's text without its leading image name).
    let img = decode_image(&bytes, &meta.image).map_err(|e| {
        let text = e.to_string();
        let prefix = format!("{}: ", meta.image);
        missing(text.strip_prefix(&prefix).unwrap_or(&text).to_string())
    })?;
    let (occ, free) = (meta.occupied_thresh, meta.free_thresh);
    let values: Vec<f32> = (0..img.grey.len())
        .map(|i| {
            if !img.opaque[i] {
                return NO_FLY;
            }
            if meta.mode == Mode::Raw {
                let v = img.raw[i];
                return if v >= 100 { NO_FLY } else { v as f32 / 100.0 };
            }
            let g = img.grey[i];
            let p = if meta.negate { g } else { 1.0 - g };
            if p >= occ {
                NO_FLY
            } else if p <= free {
                match meta.mode {
                    Mode::Trinary => uniform as f32,
                    _ => 0.0,
                }
            } else {
                match meta.mode {
                    // Unknown space is not known to be safe.
                    Mode::Trinary => NO_FLY,
                    _ => (((p - free) / (occ - free)) as f32).min(0.999_999),
                }
            }
        })
        .collect();
    let r_min = match meta.mode {
        Mode::Trinary => opts.r_min_or_default(uniform),
        _ => opts.r_min.unwrap_or(DEFAULT_R_MIN),
    };
    let grid = RiskGrid::new(img.width, img.height, meta.resolution, r_min, values)
        .map_err(|e| FormatError::Grid {
            file: file.to_string(),
            error: e,
        })?
        .with_geo(meta.geo);
    Ok(Nav2Map { grid, meta })
}

/// Decodes a PGM (P2 or P5, 8 or 16 bit) or PNG image, recognised by its first bytes.
/// Errors name the image as the file (`image` is its name) and a byte in it.
pub fn decode_image(bytes: &[u8], image: &str) -> Result<Image, FormatError> {
    if bytes.starts_with(&[0x89, b'P', b'N', b'G']) {
        decode_png(bytes, image)
    } else if bytes.starts_with(b"P5") || bytes.starts_with(b"P2") {
        decode_pgm(bytes, image)
    } else {
        Err(FormatError::BadHeader {
            file: image.to_string(),
            at: Location::Byte(0),
            field: "magic".into(),
            detail: "not a PGM (P2/P5) or PNG image".into(),
        })
    }
}

/// Skips whitespace and `#` comments (to the end of their line) in a PGM.
fn skip_space(b: &[u8], pos: &mut usize) {
    loop {
        while *pos < b.len() && b[*pos].is_ascii_whitespace() {
            *pos += 1;
        }
        if *pos < b.len() && b[*pos] == b'#' {
            while *pos < b.len() && b[*pos] != b'\n' {
                *pos += 1;
            }
            continue;
        }
        break;
    }
}

/// Names pixel `i` of an image `width` wide by its row and column too, which is how a user
/// finds it in an image editor.
fn pixel_field(i: usize, width: u32) -> String {
    format!(
        "pixel {i} (row {}, column {})",
        i / width as usize,
        i % width as usize
    )
}

fn decode_pgm(b: &[u8], image: &str) -> Result<Image, FormatError> {
    let ascii = b[1] == b'2';
    let mut pos = 2;
    // Header tokens: width, height, maxval, separated by whitespace and `#` comments.
    let next_token = |pos: &mut usize, field: &str| -> Result<(u32, usize), FormatError> {
        skip_space(b, pos);
        let start = *pos;
        while *pos < b.len() && b[*pos].is_ascii_digit() {
            *pos += 1;
        }
        if start == *pos {
            return Err(if start >= b.len() {
                FormatError::Truncated {
                    file: image.to_string(),
                    at: Location::Byte(start),
                    field: field.to_string(),
                    detail: "the PGM header ends early".into(),
                }
            } else {
                FormatError::BadHeader {
                    file: image.to_string(),
                    at: Location::Byte(start),
                    field: field.to_string(),
                    detail: format!("expected a number, found byte 0x{:02x}", b[start]),
                }
            });
        }
        let t = std::str::from_utf8(&b[start..*pos]).unwrap_or_default();
        t.parse::<u32>()
            .map(|v| (v, start))
            .map_err(|_| FormatError::BadValue {
                file: image.to_string(),
                at: Location::Byte(start),
                field: field.to_string(),
                value: t.to_string(),
                detail: "number too large".into(),
            })
    };
    let (width, at_w) = next_token(&mut pos, "width")?;
    let (height, at_h) = next_token(&mut pos, "height")?;
    let (maxval, at_m) = next_token(&mut pos, "maxval")?;
    for (v, at, f) in [(width, at_w, "width"), (height, at_h, "height")] {
        if v == 0 {
            return Err(FormatError::BadValue {
                file: image.to_string(),
                at: Location::Byte(at),
                field: f.into(),
                value: "0".into(),
                detail: "must be at least 1".into(),
            });
        }
    }
    if maxval == 0 || maxval > 65535 {
        return Err(FormatError::BadValue {
            file: image.to_string(),
            at: Location::Byte(at_m),
            field: "maxval".into(),
            value: maxval.to_string(),
            detail: "must be in 1..=65535".into(),
        });
    }
    let n = width as u64 * height as u64;
    if n > 1 << 31 {
        return Err(FormatError::BadHeader {
            file: image.to_string(),
            at: Location::Byte(at_w),
            field: "width x height".into(),
            detail: format!("{width} x {height} is too large"),
        });
    }
    let n = n as usize;
    // The header's size is not trusted for a reservation: a 23-byte file can announce
    // 46340 x 46340 pixels. Each P2 value takes at least a digit and a separator; P5
    // reserves once the data is known to hold the raster.
    let mut raw = Vec::new();
    if ascii {
        raw.reserve(n.min((b.len() - pos) / 2 + 1));
        let mut p = pos;
        for i in 0..n {
            skip_space(b, &mut p);
            let start = p;
            if start >= b.len() {
                return Err(FormatError::Truncated {
                    file: image.to_string(),
                    at: Location::Byte(start),
                    field: "pixels".into(),
                    detail: format!("{i} of {width} x {height} = {n} pixels"),
                });
            }
            while p < b.len() && !b[p].is_ascii_whitespace() {
                p += 1;
            }
            // The whole token is the value: `3x` or `-3` is one bad pixel, not a pixel 3
            // followed by a malformed one.
            let token = String::from_utf8_lossy(&b[start..p]);
            let bad = |detail: String| FormatError::BadValue {
                file: image.to_string(),
                at: Location::Byte(start),
                field: pixel_field(i, width),
                value: token.to_string(),
                detail,
            };
            let v = match token.parse::<u32>() {
                Ok(v) if v <= maxval => v,
                Ok(_) => return Err(bad(format!("above maxval {maxval}"))),
                Err(_) => return Err(bad(format!("expected an integer in 0..={maxval}"))),
            };
            raw.push(v as u16);
        }
        // Trailing whitespace and comments are harmless; more values mean the header's size
        // is not the image's.
        skip_space(b, &mut p);
        if p < b.len() {
            let at = p;
            let mut more = 0;
            while p < b.len() {
                while p < b.len() && !b[p].is_ascii_whitespace() {
                    p += 1;
                }
                more += 1;
                skip_space(b, &mut p);
            }
            return Err(FormatError::WrongDimensions {
                file: image.to_string(),
                at: Location::Byte(at),
                field: "pixels".into(),
                detail: format!(
                    "{more} more value{} after the {width} x {height} = {n} pixels",
                    if more == 1 { "" } else { "s" }
                ),
            });
        }
    } else {
        // Exactly one whitespace byte separates maxval from the binary data.
        if pos >= b.len() || !b[pos].is_ascii_whitespace() {
            return Err(FormatError::Truncated {
                file: image.to_string(),
                at: Location::Byte(pos),
                field: "pixels".into(),
                detail: "no pixel data after the PGM header".into(),
            });
        }
        pos += 1;
        let bpp = if maxval > 255 { 2 } else { 1 };
        let need = n * bpp;
        let data = &b[pos..];
        if data.len() < need {
            return Err(FormatError::Truncated {
                file: image.to_string(),
                at: Location::Byte(b.len()),
                field: "pixels".into(),
                detail: format!(
                    "{} bytes of pixel data, {width} x {height} x {bpp} = {need} needed",
                    data.len()
                ),
            });
        }
        // Bytes after the raster mean the header's size is not the image's. Exactly one is
        // the mark of a header written with CRLF line ends: the `\r` is taken for the single
        // separator and the `\n` for the first pixel, so every pixel would be read one late.
        if data.len() > need {
            let extra = data.len() - need;
            let (s, hint) = if extra == 1 {
                (
                    "",
                    "; a header ending in CRLF (`\\r\\n`) gives exactly one: its `\\n` is read \
                     as the first pixel, shifting the raster by one byte",
                )
            } else {
                ("s", "")
            };
            return Err(FormatError::WrongDimensions {
                file: image.to_string(),
                at: Location::Byte(pos + need),
                field: "pixels".into(),
                detail: format!(
                    "{extra} byte{s} after the {width} x {height} x {bpp} = {need} bytes of pixel \
                     data{hint}"
                ),
            });
        }
        raw.reserve(n);
        for i in 0..n {
            let v = if bpp == 2 {
                u16::from_be_bytes([data[2 * i], data[2 * i + 1]])
            } else {
                data[i] as u16
            };
            if v as u32 > maxval {
                return Err(FormatError::BadValue {
                    file: image.to_string(),
                    at: Location::Byte(pos + i * bpp),
                    field: pixel_field(i, width),
                    value: v.to_string(),
                    detail: format!("above maxval {maxval}"),
                });
            }
            raw.push(v);
        }
    }
    let m = maxval as f64;
    Ok(Image {
        width,
        height,
        grey: raw.iter().map(|&v| v as f64 / m).collect(),
        raw,
        opaque: vec![true; n],
    })
}

/// A `png` decoding error in the shape of the other image errors, with the decoder's own
/// message. The crate's errors carry no position, so the file is fed again to its streaming
/// decoder chunk by chunk: the chunk in which the same error comes up is the place and its
/// type the value. An end of file is placed where the file ends; an error the stream decoder
/// does not raise (the header's rows outrun the image data) where the image data ends.
fn png_error(bytes: &[u8], image: &str, e: &png::DecodingError) -> FormatError {
    let message = e.to_string();
    let detail = format!("cannot decode PNG: {}", plain_chunk_types(&message));
    if matches!(e, png::DecodingError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof)
    {
        return FormatError::Truncated {
            file: image.to_string(),
            at: Location::Byte(bytes.len()),
            field: "PNG data".into(),
            detail,
        };
    }
    match png_failing_chunk(bytes, &message) {
        Ok((at, value)) => FormatError::BadValue {
            file: image.to_string(),
            at: Location::Byte(at),
            field: "PNG data".into(),
            value,
            detail,
        },
        Err(image_data_end) => FormatError::WrongDimensions {
            file: image.to_string(),
            at: Location::Byte(image_data_end),
            field: "PNG data".into(),
            detail,
        },
    }
}

/// Where `png`'s streaming decoder fails with `message`: the offset of the chunk (0 for the
/// signature) and its type (the signature's bytes), escaped. Otherwise the offset where the
/// last IDAT chunk ends (the file's length without one).
fn png_failing_chunk(bytes: &[u8], message: &str) -> Result<(usize, String), usize> {
    let mut dec = png::StreamingDecoder::new();
    let mut sink = Vec::new();
    let (mut start, mut end) = (0, bytes.len().min(8));
    let mut idat_end = None;
    loop {
        let mut pos = start;
        // The decoder may take a few steps without consuming a byte, never many.
        let mut idle = 0;
        while pos < end && idle < 16 {
            match dec.update(&bytes[pos..end], &mut sink) {
                Ok((0, _)) => idle += 1,
                Ok((k, _)) => {
                    pos += k;
                    idle = 0;
                }
                Err(e) if e.to_string() == message => {
                    let name = if start == 0 {
                        &bytes[..end]
                    } else {
                        &bytes[(start + 4).min(end)..(start + 8).min(end)]
                    };
                    return Ok((start, name.escape_ascii().to_string()));
                }
                Err(_) => return Err(idat_end.unwrap_or(bytes.len())),
            }
            // The pixels are not needed, only where the decoder stops.
            sink.clear();
        }
        if end >= bytes.len() {
            return Err(idat_end.unwrap_or(bytes.len()));
        }
        start = end;
        end = match bytes.get(start..start + 8) {
            Some(h) => {
                let len = u32::from_be_bytes([h[0], h[1], h[2], h[3]]) as usize;
                let end = start
                    .saturating_add(12)
                    .saturating_add(len)
                    .min(bytes.len());
                if &h[4..] == b"IDAT" {
                    idat_end = Some(end);
                }
                end
            }
            None => bytes.len(),
        };
    }
}

/// `png` names chunks in its messages by their `Debug` form
/// (`ChunkType { type: IDAT, critical: true, ... }`); a user knows them as `IDAT`.
fn plain_chunk_types(message: &str) -> String {
    const OPEN: &str = "ChunkType { type: ";
    let mut out = String::new();
    let mut rest = message;
    while let Some(i) = rest.find(OPEN) {
        let after = &rest[i + OPEN.len()..];
        let (Some(comma), Some(close)) = (after.find(','), after.find('}')) else {
            break;
        };
        out.push_str(&rest[..i]);
        out.push_str(&after[..comma.min(close)]);
        rest = &after[close + 1..];
    }
    out.push_str(rest);
    out
}

fn decode_png(bytes: &[u8], image: &str) -> Result<Image, FormatError> {
    let mut dec = png::Decoder::new(bytes);
    dec.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = dec.read_info().map_err(|e| png_error(bytes, image, &e))?;
    // The header's size is checked before the pixel buffer is allocated: a 100-byte file
    // can announce 200000 x 200000 pixels. Deflate expands at most 1032 to 1, so pixel data
    // larger than that bound of the file cannot be in it.
    let (w, h) = (reader.info().width, reader.info().height);
    if w as u64 * h as u64 > 1 << 31 {
        return Err(FormatError::BadHeader {
            file: image.to_string(),
            at: Location::Byte(16),
            field: "width x height".into(),
            detail: format!("{w} x {h} is too large"),
        });
    }
    let out_len = reader.output_buffer_size();
    if out_len as u64 > 1032 * bytes.len() as u64 + 4096 {
        return Err(FormatError::Truncated {
            file: image.to_string(),
            at: Location::Byte(bytes.len()),
            field: "pixels".into(),
            detail: format!(
                "{} bytes of PNG cannot hold {w} x {h} pixels ({out_len} bytes decoded)",
                bytes.len()
            ),
        });
    }
    let mut buf = vec![0; out_len];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| png_error(bytes, image, &e))?;
    let (w, h) = (info.width, info.height);
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        // The colour type is byte 25, in IHDR.
        png::ColorType::Indexed => {
            return Err(FormatError::BadValue {
                file: image.to_string(),
                at: Location::Byte(25),
                field: "colour type".into(),
                value: "indexed".into(),
                detail: "the decoder did not expand the palette".into(),
            });
        }
    };
    let n = w as usize * h as usize;
    let mut grey = Vec::with_capacity(n);
    let mut raw = Vec::with_capacity(n);
    let mut opaque = Vec::with_capacity(n);
    for y in 0..h as usize {
        let row = &buf[y * info.line_size..];
        for x in 0..w as usize {
            let px = &row[x * channels..(x + 1) * channels];
            let (colour, alpha) = match channels {
                1 => (&px[..1], 255),
                2 => (&px[..1], px[1]),
                3 => (&px[..3], 255),
                _ => (&px[..3], px[3]),
            };
            let sum: u32 = colour.iter().map(|&c| c as u32).sum();
            let v = (sum as f64 / colour.len() as f64).round() as u16;
            raw.push(v);
            grey.push(sum as f64 / (255.0 * colour.len() as f64));
            opaque.push(alpha == 255);
        }
    }
    Ok(Image {
        width: w,
        height: h,
        grey,
        raw,
        opaque,
    })
}

/// How [`write`] encodes risk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WriteMode {
    /// Grey encodes the risk (the risk-map recipe).
    #[default]
    Scale,
    /// Only free / occupied (Nav2's own map_saver convention: 254 free, 0 occupied).
    Trinary,
}

/// The two files of a Nav2 map.
#[derive(Debug, Clone, PartialEq)]
pub struct Nav2Files {
    pub yaml: String,
    pub pgm: Vec<u8>,
}

/// Writes `grid` as a Nav2 YAML naming `image_name` plus a binary 8-bit PGM. The origin is
/// `(0, 0, 0)`, our world frame; the geo-reference, if any, goes into the `geo_*` keys.
pub fn write(grid: &RiskGrid, image_name: &str, mode: WriteMode) -> Nav2Files {
    let mut yaml = String::new();
    let quoted = image_name.contains([':', '#', ' ', '\'', '"']);
    if quoted {
        let _ = writeln!(yaml, "image: \"{image_name}\"");
    } else {
        let _ = writeln!(yaml, "image: {image_name}");
    }
    let (mode_s, occ, free) = match mode {
        WriteMode::Scale => ("scale", 1.0, 0.0),
        WriteMode::Trinary => ("trinary", 0.65, 0.196),
    };
    let _ = writeln!(yaml, "mode: {mode_s}");
    let _ = writeln!(yaml, "resolution: {}", grid.cell_size_m());
    let _ = writeln!(yaml, "origin: [0.0, 0.0, 0.0]");
    let _ = writeln!(yaml, "negate: 0");
    let _ = writeln!(yaml, "occupied_thresh: {occ:?}");
    let _ = writeln!(yaml, "free_thresh: {free:?}");
    if let Some(g) = grid.geo() {
        let _ = writeln!(yaml, "geo_lat_deg: {}", g.lat_deg);
        let _ = writeln!(yaml, "geo_lon_deg: {}", g.lon_deg);
        let _ = writeln!(yaml, "geo_height_m: {}", g.height_m);
    }
    let mut pgm = format!("P5\n{} {}\n255\n", grid.width(), grid.height()).into_bytes();
    pgm.extend(grid.values().iter().map(|&v| {
        if v >= NO_FLY {
            0u8
        } else {
            match mode {
                // Grey 0 would read back as occupied: keep flyable cells at 1 or above.
                WriteMode::Scale => (255.0 * (1.0 - v as f64)).round().clamp(1.0, 255.0) as u8,
                WriteMode::Trinary => 254,
            }
        }
    }));
    Nav2Files { yaml, pgm }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edit_distance_counts_single_character_edits() {
        assert_eq!(edit_distance("mdoe", "mode"), 2);
        assert_eq!(edit_distance("negat", "negate"), 1);
        assert_eq!(edit_distance("", "mode"), 4);
        assert_eq!(edit_distance("image", "image"), 0);
        assert_eq!(edit_distance("resolutoin", "resolution"), 2);
    }

    #[test]
    fn comments_outside_quotes_only() {
        assert_eq!(strip_comment("image: a.pgm # c"), "image: a.pgm ");
        assert_eq!(strip_comment("image: \"a #1.pgm\""), "image: \"a #1.pgm\"");
        assert_eq!(strip_comment("# all"), "");
    }

    /// A valid 4 x 4 grey PNG whose header then claims `w x h` (with its CRC fixed).
    fn png_claiming(w: u32, h: u32) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, 4, 4);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Eight);
            let mut wr = enc.write_header().unwrap();
            wr.write_image_data(&[200; 16]).unwrap();
        }
        // IHDR: length at 8, type at 12, width at 16, height at 20, CRC at 29.
        out[16..20].copy_from_slice(&w.to_be_bytes());
        out[20..24].copy_from_slice(&h.to_be_bytes());
        let crc = crate::formats::rpm::crc32(&out[12..29]);
        out[29..33].copy_from_slice(&crc.to_be_bytes());
        out
    }

    fn pgm_error(bytes: &[u8]) -> String {
        decode_image(bytes, "m.pgm").unwrap_err().to_string()
    }

    #[test]
    fn p2_pixel_that_is_not_a_number_is_a_bad_pixel_value() {
        // Pixel 2 starts at byte 13, after `P2\n2 2\n9\n1 2\n`.
        for (bytes, value) in [
            (&b"P2\n2 2\n9\n1 2\n-3 4\n"[..], "-3"),
            (b"P2\n2 2\n9\n1 2\nabc 4\n", "abc"),
            (b"P2\n2 2\n9\n1 2\n3x 4\n", "3x"),
            (b"P2\n2 2\n9\n1 2\n99999999999 4\n", "99999999999"),
        ] {
            assert_eq!(
                pgm_error(bytes),
                format!(
                    "m.pgm: byte 13: bad value \"{value}\" for pixel 2 (row 1, column 0): \
                     expected an integer in 0..=9"
                )
            );
        }
    }

    #[test]
    fn data_after_the_raster_is_an_error() {
        let p5 = [b"P5\n5 4\n255\n".to_vec(), vec![200; 20]].concat();
        assert_eq!(decode_image(&p5, "m.pgm").unwrap().raw, vec![200; 20]);
        let extra = [p5, vec![0; 30]].concat();
        assert_eq!(
            pgm_error(&extra),
            "m.pgm: byte 31: wrong dimensions: pixels: 30 bytes after the 5 x 4 x 1 = 20 bytes \
             of pixel data"
        );
        // The separator after maxval is the `\r`; the `\n` was taken for the first pixel.
        let crlf = [b"P5\r\n5 4\r\n255\r\n".to_vec(), vec![200; 20]].concat();
        assert_eq!(
            pgm_error(&crlf),
            "m.pgm: byte 33: wrong dimensions: pixels: 1 byte after the 5 x 4 x 1 = 20 bytes of \
             pixel data; a header ending in CRLF (`\\r\\n`) gives exactly one: its `\\n` is \
             read as the first pixel, shifting the raster by one byte"
        );
        let p16 = [b"P5\n1 1\n65535\n".to_vec(), vec![1, 2, 3]].concat();
        assert_eq!(
            pgm_error(&p16),
            "m.pgm: byte 15: wrong dimensions: pixels: 1 byte after the 1 x 1 x 2 = 2 bytes of \
             pixel data; a header ending in CRLF (`\\r\\n`) gives exactly one: its `\\n` is \
             read as the first pixel, shifting the raster by one byte"
        );

        // P2: trailing whitespace and comments are fine, more values are not.
        let p2 = decode_image(b"P2\n2 1\n9\n1 2 \r\n\n# end\n", "m.pgm").unwrap();
        assert_eq!(p2.raw, vec![1, 2]);
        assert_eq!(
            pgm_error(b"P2\n2 1\n9\n1 2 3 # c\n 4\n"),
            "m.pgm: byte 13: wrong dimensions: pixels: 2 more values after the 2 x 1 = 2 pixels"
        );
        assert_eq!(
            pgm_error(b"P2\n2 1\n9\n1 2\n3"),
            "m.pgm: byte 13: wrong dimensions: pixels: 1 more value after the 2 x 1 = 2 pixels"
        );
    }

    fn png_error(bytes: &[u8]) -> String {
        decode_image(bytes, "m.png").unwrap_err().to_string()
    }

    /// A chunk of `ty` and `data` with its length and CRC.
    fn chunk(ty: &[u8; 4], data: &[u8]) -> Vec<u8> {
        let body = [&ty[..], data].concat();
        let crc = crate::formats::rpm::crc32(&body);
        [
            &(data.len() as u32).to_be_bytes()[..],
            &body,
            &crc.to_be_bytes(),
        ]
        .concat()
    }

    #[test]
    fn png_errors_say_the_chunk_and_the_decoders_message() {
        // 8 signature bytes, IHDR at 8 (33 bytes in all), IDAT at 33.
        let good = png_claiming(4, 4);
        assert_eq!(&good[37..41], b"IDAT");
        let junk_first = [&good[..8], &chunk(b"junk", &[]), &good[8..]].concat();
        assert_eq!(
            png_error(&junk_first),
            "m.png: byte 8: bad value \"junk\" for PNG data: cannot decode PNG: junk chunk \
             appeared before IHDR chunk"
        );
        let idat_end = 33 + 12 + u32::from_be_bytes(good[33..37].try_into().unwrap()) as usize;
        let mut bad_zlib = good.clone();
        bad_zlib[41] ^= 0xff; // the first byte of IDAT data
        assert_eq!(
            png_error(&bad_zlib),
            "m.png: byte 33: bad value \"IDAT\" for PNG data: cannot decode PNG: Corrupt deflate \
             stream. BadZlibHeader"
        );
        let mut bad_crc = good.clone();
        bad_crc[idat_end - 1] ^= 0xff;
        let e = png_error(&bad_crc);
        assert!(
            e.starts_with(
                "m.png: byte 33: bad value \"IDAT\" for PNG data: cannot decode PNG: CRC error: \
                 expected 0x"
            ) && e.ends_with(" while decoding IDAT chunk."),
            "{e}"
        );
        let mut bad_sig = good.clone();
        bad_sig[7] = b'x';
        assert_eq!(
            png_error(&bad_sig),
            "m.png: byte 0: bad value \"\\\\x89PNG\\\\r\\\\n\\\\x1ax\" for PNG data: cannot decode \
             PNG: Invalid PNG signature."
        );
        // The file ends inside the IDAT chunk.
        assert_eq!(
            png_error(&good[..50]),
            "m.png: byte 50: truncated file: PNG data: cannot decode PNG: unexpected end of file"
        );
        // The header says 5 rows, the image data holds 4: the stream itself is well formed.
        let tall = png_claiming(4, 5);
        let idat_end = 33 + 12 + u32::from_be_bytes(tall[33..37].try_into().unwrap()) as usize;
        assert_eq!(
            png_error(&tall),
            format!(
                "m.png: byte {idat_end}: wrong dimensions: PNG data: cannot decode PNG: IDAT or \
                 fDAT chunk does not have enough data for image."
            )
        );
    }

    #[test]
    fn png_size_is_checked_before_the_pixels_are_allocated() {
        let img = decode_image(&png_claiming(4, 4), "m.png").unwrap();
        assert_eq!((img.width, img.height, img.raw[0]), (4, 4, 200));
        // Before the check this aborted the process allocating 40 GB.
        let e = decode_image(&png_claiming(200_000, 200_000), "m.png").unwrap_err();
        assert_eq!(
            e.to_string(),
            "m.png: byte 16: bad header: width x height: 200000 x 200000 is too large"
        );
        let e = decode_image(&png_claiming(30_000, 30_000), "m.png").unwrap_err();
        assert!(
            matches!(&e, FormatError::Truncated { field, .. } if field == "pixels"),
            "{e}"
        );
        assert!(
            e.to_string().contains("cannot hold 30000 x 30000 pixels"),
            "{e}"
        );
    }
}
