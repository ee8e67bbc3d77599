//! Population inputs: density units, ESRI ASCII and GeoTIFF density grids, census tables per
//! area code, and time-of-day factors.
//!
//! Densities are converted to people per m^2 on reading. A grid is geo-referenced in either
//! WGS84 degrees (`x` = longitude, `y` = latitude) or the map's own world metres; each target
//! cell takes the value of the source pixel under its centre (nearest neighbour: density is
//! intensive, so no area weighting is needed when the source pixels are coarser than cells).

use std::collections::BTreeMap;

use serde_json::Value;

use super::InputError;

/// Unit of a population density in an input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DensityUnit {
    PerM2,
    PerHa,
    PerKm2,
}

impl DensityUnit {
    /// Parses `people_per_m2`, `people_per_ha` (or `people_per_hectare`), `people_per_km2`;
    /// anything else is an error naming `source` and `field`.
    pub fn parse(s: &str, source: &str, field: &str) -> Result<Self, InputError> {
        match s.trim().to_ascii_lowercase().as_str() {
            "people_per_m2" | "persons_per_m2" => Ok(Self::PerM2),
            "people_per_ha" | "people_per_hectare" | "persons_per_ha" | "persons_per_hectare" => {
                Ok(Self::PerHa)
            }
            "people_per_km2" | "persons_per_km2" => Ok(Self::PerKm2),
            other => Err(InputError::field(
                source,
                field,
                format!(
                    "unknown population density unit {other:?}: expected people_per_m2, \
                     people_per_ha or people_per_km2"
                ),
            )),
        }
    }

    /// Multiply by this to get people per m^2.
    pub fn to_per_m2(self) -> f64 {
        match self {
            Self::PerM2 => 1.0,
            Self::PerHa => 1e-4,
            Self::PerKm2 => 1e-6,
        }
    }
}

/// Coordinate system of a density grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RasterCrs {
    /// `x` = longitude, `y` = latitude, degrees.
    Wgs84,
    /// The map's world frame (metres east / north of its south-west corner).
    Local,
}

impl RasterCrs {
    pub fn parse(s: &str, source: &str, field: &str) -> Result<Self, InputError> {
        match s.trim().to_ascii_lowercase().as_str() {
            "wgs84" | "epsg:4326" | "lonlat" => Ok(Self::Wgs84),
            "local" | "world" => Ok(Self::Local),
            other => Err(InputError::field(
                source,
                field,
                format!("unknown coordinate system {other:?}: expected wgs84 or local"),
            )),
        }
    }
}

/// A density grid, people per m^2, row 0 = north.
#[derive(Debug, Clone, PartialEq)]
pub struct DensityRaster {
    pub ncols: usize,
    pub nrows: usize,
    /// `x` of the west edge of column 0.
    pub west: f64,
    /// `y` of the north edge of row 0.
    pub north: f64,
    pub pixel_w: f64,
    pub pixel_h: f64,
    /// People per m^2; NaN = no data.
    pub values: Vec<f64>,
}

impl DensityRaster {
    /// Value at `(x, y)` in the raster's coordinates, `None` outside or on no-data.
    pub fn sample(&self, x: f64, y: f64) -> Option<f64> {
        let c = ((x - self.west) / self.pixel_w).floor();
        let r = ((self.north - y) / self.pixel_h).floor();
        if !(c >= 0.0 && r >= 0.0 && (c as usize) < self.ncols && (r as usize) < self.nrows) {
            return None;
        }
        let v = self.values[r as usize * self.ncols + c as usize];
        v.is_finite().then_some(v)
    }

    /// `(west, south, east, north)`.
    pub fn bounds(&self) -> (f64, f64, f64, f64) {
        (
            self.west,
            self.north - self.nrows as f64 * self.pixel_h,
            self.west + self.ncols as f64 * self.pixel_w,
            self.north,
        )
    }

    /// Reads an ESRI ASCII grid (`ncols`, `nrows`, `xllcorner|xllcenter`,
    /// `yllcorner|yllcenter`, `cellsize`, optional `NODATA_value`, then the rows from north).
    pub fn from_esri_ascii(
        text: &str,
        source: &str,
        unit: DensityUnit,
    ) -> Result<Self, InputError> {
        // Editors on Windows save a byte-order mark; it is not part of the first key.
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut header: BTreeMap<String, (f64, usize)> = BTreeMap::new();
        let mut lines = text.lines().enumerate().peekable();
        while let Some(&(ln, line)) = lines.peek() {
            let mut it = line.split_whitespace();
            let Some(key) = it.next() else {
                lines.next();
                continue;
            };
            // The header ends at the first line that starts with a number (`nan` and `inf`
            // included: a data row may start with no-data).
            if !key.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
                || key.parse::<f64>().is_ok()
            {
                break;
            }
            let key = key.to_ascii_lowercase();
            const KEYS: [&str; 8] = [
                "ncols",
                "nrows",
                "xllcorner",
                "xllcenter",
                "yllcorner",
                "yllcenter",
                "cellsize",
                "nodata_value",
            ];
            if !KEYS.contains(&key.as_str()) {
                return Err(InputError::syntax(
                    source,
                    ln + 1,
                    1,
                    format!(
                        "unknown header `{key}`: expected one of {}",
                        KEYS.join(", ")
                    ),
                ));
            }
            if let Some(&(_, first)) = header.get(&key) {
                return Err(InputError::syntax(
                    source,
                    ln + 1,
                    1,
                    format!("header `{key}` repeated (first on line {first})"),
                ));
            }
            let val = it.next().ok_or_else(|| {
                InputError::syntax(source, ln + 1, 1, format!("header `{key}` without a value"))
            })?;
            let v: f64 = val.parse().map_err(|_| {
                InputError::syntax(
                    source,
                    ln + 1,
                    1,
                    format!("header `{key}`: not a number: {val:?}"),
                )
            })?;
            header.insert(key, (v, ln + 1));
            lines.next();
        }
        let get = |k: &str| header.get(k).map(|&(v, _)| v);
        let need = |k: &str| {
            get(k).ok_or_else(|| InputError::field(source, k, "missing from the ESRI ASCII header"))
        };
        let count = |k: &str| -> Result<usize, InputError> {
            let v = need(k)?;
            if v >= 1.0 && v.fract() == 0.0 && v < 1e8 {
                Ok(v as usize)
            } else {
                Err(InputError::field(
                    source,
                    k,
                    format!("must be a positive integer, got {v}"),
                ))
            }
        };
        let ncols = count("ncols")?;
        let nrows = count("nrows")?;
        let cs = need("cellsize")?;
        if !(cs.is_finite() && cs > 0.0) {
            return Err(InputError::field(
                source,
                "cellsize",
                format!("must be positive, got {cs}"),
            ));
        }
        let west = match (get("xllcorner"), get("xllcenter")) {
            (Some(x), _) => x,
            (None, Some(x)) => x - cs / 2.0,
            _ => {
                return Err(InputError::field(
                    source,
                    "xllcorner",
                    "missing (or xllcenter)",
                ));
            }
        };
        let south = match (get("yllcorner"), get("yllcenter")) {
            (Some(y), _) => y,
            (None, Some(y)) => y - cs / 2.0,
            _ => {
                return Err(InputError::field(
                    source,
                    "yllcorner",
                    "missing (or yllcenter)",
                ));
            }
        };
        let nodata = get("nodata_value");
        let f = unit.to_per_m2();
        // By what the text can hold (a value and its separator take two bytes), not by the
        // header: a short file announcing a huge grid must fail on its data, not abort.
        let mut values = Vec::with_capacity((ncols * nrows).min(text.len() / 2 + 1));
        for (ln, line) in lines {
            // One grid row per line, as GIS tools write them: a line of another length means
            // the header does not fit the data, which read as one stream would shift silently.
            let got = line.split_whitespace().count();
            if got != 0 && got != ncols {
                return Err(InputError::syntax(
                    source,
                    ln + 1,
                    1,
                    format!("{got} values on this row, the header says ncols {ncols}"),
                ));
            }
            for (col, tok) in line.split_whitespace().enumerate() {
                let v: f64 = tok.parse().map_err(|_| {
                    InputError::syntax(source, ln + 1, col + 1, format!("not a number: {tok:?}"))
                })?;
                if v.is_infinite() {
                    return Err(InputError::syntax(
                        source,
                        ln + 1,
                        col + 1,
                        format!(
                            "infinite population density {tok:?} (no-data is NaN or NODATA_value)"
                        ),
                    ));
                }
                if nodata == Some(v) || v.is_nan() {
                    values.push(f64::NAN);
                } else if v < 0.0 {
                    return Err(InputError::syntax(
                        source,
                        ln + 1,
                        col + 1,
                        format!("negative population density {v}"),
                    ));
                } else {
                    values.push(v * f);
                }
            }
        }
        if values.len() != ncols * nrows {
            return Err(InputError::field(
                source,
                "data",
                format!(
                    "expected {} values ({ncols} x {nrows}), got {}",
                    ncols * nrows,
                    values.len()
                ),
            ));
        }
        Ok(Self {
            ncols,
            nrows,
            west,
            north: south + nrows as f64 * cs,
            pixel_w: cs,
            pixel_h: cs,
            values,
        })
    }

    /// Reads a single-band GeoTIFF: geo-reference from `ModelPixelScaleTag` (33550) and
    /// `ModelTiepointTag` (33922), no-data from `GDAL_NODATA` (42113). Pixels are taken as
    /// areas (GeoTIFF's default `PixelIsArea`).
    pub fn from_geotiff(bytes: &[u8], source: &str, unit: DensityUnit) -> Result<Self, InputError> {
        use tiff::decoder::{Decoder, DecodingResult};
        use tiff::tags::Tag;
        let terr =
            |field: &str, e: tiff::TiffError| InputError::field(source, field, e.to_string());
        let mut dec = Decoder::new(std::io::Cursor::new(bytes)).map_err(|e| terr("(header)", e))?;
        let (w, h) = dec.dimensions().map_err(|e| terr("ImageWidth", e))?;
        match dec
            .colortype()
            .map_err(|e| terr("PhotometricInterpretation", e))?
        {
            tiff::ColorType::Gray(8 | 16 | 32 | 64) => {}
            // The decoder hands other widths over as if they were whole bytes: a 7-bit band
            // of floats would read as garbage densities.
            tiff::ColorType::Gray(bits) => {
                return Err(InputError::field(
                    source,
                    "BitsPerSample",
                    format!("{bits} bits per sample: expected 8, 16, 32 or 64"),
                ));
            }
            other => {
                return Err(InputError::field(
                    source,
                    "SamplesPerPixel",
                    format!("expected a single-band (grey) image, got {other:?}"),
                ));
            }
        }
        let scale = dec
            .get_tag_f64_vec(Tag::ModelPixelScaleTag)
            .map_err(|e| terr("ModelPixelScaleTag", e))?;
        let tie = dec
            .get_tag_f64_vec(Tag::ModelTiepointTag)
            .map_err(|e| terr("ModelTiepointTag", e))?;
        if scale.len() < 2
            || !(scale[0] > 0.0 && scale[1] > 0.0 && scale[0].is_finite() && scale[1].is_finite())
        {
            return Err(InputError::field(
                source,
                "ModelPixelScaleTag",
                format!("expected positive [sx, sy, sz], got {scale:?}"),
            ));
        }
        if tie.len() < 6 || !tie[..6].iter().all(|v| v.is_finite()) {
            return Err(InputError::field(
                source,
                "ModelTiepointTag",
                format!("expected finite [i, j, k, x, y, z], got {tie:?}"),
            ));
        }
        let nodata: Option<f64> = match dec.get_tag_ascii_string(Tag::GdalNodata) {
            Ok(s) => s.trim_matches(char::from(0)).trim().parse().ok(),
            Err(_) => None,
        };
        let img = dec.read_image().map_err(|e| terr("(image data)", e))?;
        let raw: Vec<f64> = match img {
            DecodingResult::U8(v) => v.into_iter().map(f64::from).collect(),
            DecodingResult::U16(v) => v.into_iter().map(f64::from).collect(),
            DecodingResult::U32(v) => v.into_iter().map(f64::from).collect(),
            DecodingResult::U64(v) => v.into_iter().map(|x| x as f64).collect(),
            DecodingResult::I8(v) => v.into_iter().map(f64::from).collect(),
            DecodingResult::I16(v) => v.into_iter().map(f64::from).collect(),
            DecodingResult::I32(v) => v.into_iter().map(f64::from).collect(),
            DecodingResult::I64(v) => v.into_iter().map(|x| x as f64).collect(),
            DecodingResult::F32(v) => v.into_iter().map(f64::from).collect(),
            DecodingResult::F64(v) => v,
        };
        let (ncols, nrows) = (w as usize, h as usize);
        if raw.len() != ncols * nrows {
            return Err(InputError::field(
                source,
                "(image data)",
                format!("expected {} samples, got {}", ncols * nrows, raw.len()),
            ));
        }
        let f = unit.to_per_m2();
        let mut values = Vec::with_capacity(raw.len());
        for (i, v) in raw.into_iter().enumerate() {
            if v.is_infinite() {
                return Err(InputError::field(
                    source,
                    "(image data)",
                    format!(
                        "infinite population density at row {}, column {} (no-data is NaN or GDAL_NODATA)",
                        i / ncols,
                        i % ncols
                    ),
                ));
            }
            if nodata == Some(v) || v.is_nan() {
                values.push(f64::NAN);
            } else if v < 0.0 {
                return Err(InputError::field(
                    source,
                    "(image data)",
                    format!(
                        "negative population density {v} at row {}, column {}",
                        i / ncols,
                        i % ncols
                    ),
                ));
            } else {
                values.push(v * f);
            }
        }
        let (sx, sy) = (scale[0], scale[1]);
        Ok(Self {
            ncols,
            nrows,
            west: tie[3] - tie[0] * sx,
            north: tie[4] + tie[1] * sy,
            pixel_w: sx,
            pixel_h: sy,
            values,
        })
    }
}

/// A census table: density (people per m^2) per area code.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PopulationTable {
    pub density_per_m2: BTreeMap<String, f64>,
}

impl PopulationTable {
    /// Reads a CSV with a header row; `code_column` and `density_column` name the columns.
    pub fn from_csv(
        text: &str,
        source: &str,
        code_column: &str,
        density_column: &str,
        unit: DensityUnit,
    ) -> Result<Self, InputError> {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let (_, header) = lines
            .next()
            .ok_or_else(|| InputError::field(source, "(header)", "empty table"))?;
        let cols: Vec<&str> = header
            .split(',')
            .map(|c| c.trim().trim_matches('"'))
            .collect();
        let find = |name: &str| {
            cols.iter().position(|c| *c == name).ok_or_else(|| {
                InputError::field(
                    source,
                    name,
                    format!("no such column; the header has {cols:?}"),
                )
            })
        };
        let (ci, di) = (find(code_column)?, find(density_column)?);
        let f = unit.to_per_m2();
        let mut out = BTreeMap::new();
        for (ln, line) in lines {
            let cells: Vec<&str> = line
                .split(',')
                .map(|c| c.trim().trim_matches('"'))
                .collect();
            let (Some(code), Some(d)) = (cells.get(ci), cells.get(di)) else {
                return Err(InputError::syntax(
                    source,
                    ln + 1,
                    1,
                    format!("expected {} columns", cols.len()),
                ));
            };
            let v: f64 = d
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite() && *v >= 0.0)
                .ok_or_else(|| {
                    InputError::syntax(
                        source,
                        ln + 1,
                        di + 1,
                        format!("column `{density_column}`: not a non-negative number: {d:?}"),
                    )
                })?;
            out.insert(code.to_string(), v * f);
        }
        Ok(Self {
            density_per_m2: out,
        })
    }
}

/// A census area: its code and its rings (outer first), WGS84.
pub type CensusArea = (String, Vec<Vec<crate::geo::LatLon>>);

/// Census areas from a GeoJSON FeatureCollection of (Multi)Polygons: `(code, rings)` per
/// polygon, the code read from the feature property `code_property`. Coordinates are
/// `[lon, lat]`; the first ring of each polygon is its outer ring.
pub fn parse_area_polygons(
    text: &str,
    source: &str,
    code_property: &str,
) -> Result<Vec<CensusArea>, InputError> {
    let zones = super::geozones::parse_geozones(text, source)?;
    let doc: Value = serde_json::from_str(text)
        .map_err(|e| InputError::syntax(source, e.line(), e.column(), e.to_string()))?;
    let feats = doc
        .get("features")
        .and_then(Value::as_array)
        .ok_or_else(|| {
            InputError::field(
                source,
                "features",
                "expected a GeoJSON FeatureCollection of census areas",
            )
        })?;
    let mut out = Vec::new();
    for (i, (f, z)) in feats.iter().zip(zones).enumerate() {
        let code = f
            .get("properties")
            .and_then(|p| p.get(code_property))
            .and_then(|v| {
                v.as_str()
                    .map(str::to_string)
                    .or_else(|| v.as_i64().map(|n| n.to_string()))
            })
            .ok_or_else(|| {
                InputError::field(
                    source,
                    format!("features[{i}].properties.{code_property}"),
                    "missing area code",
                )
            })?;
        for s in z.shapes {
            if let super::geozones::ZoneShape::Polygon(rings) = s {
                out.push((code.clone(), rings));
            }
        }
    }
    Ok(out)
}

/// Groups of people whose numbers change differently over the day.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[repr(u8)]
pub enum PopGroup {
    Residential = 0,
    Work = 1,
    Retail = 2,
    Outdoor = 3,
}

impl PopGroup {
    pub const ALL: [PopGroup; 4] = [Self::Residential, Self::Work, Self::Retail, Self::Outdoor];
}

/// Multipliers of the daily-mean density per group and hour of the day.
#[derive(Debug, Clone, PartialEq)]
pub struct TimeProfile {
    /// `factors[hour][group]`.
    pub factors: [[f64; 4]; 24],
}

const NHAPS_JSON: &str = include_str!("data/nhaps_hourly_activity.json");

impl TimeProfile {
    /// No time-of-day variation.
    pub fn flat() -> Self {
        Self {
            factors: [[1.0; 4]; 24],
        }
    }

    /// The embedded NHAPS hourly activity shares (see `data/SOURCES.md`).
    pub fn nhaps_default() -> Self {
        Self::from_nhaps_json(NHAPS_JSON, "embedded nhaps_hourly_activity.json")
            .expect("the embedded NHAPS table parses")
    }

    /// Builds the profile from seedpod's NHAPS table: keys `"0000".."2300"`, each with shares
    /// of categories `"0".."9"`. Group shares: residential = 0+1, work = 5+7+9, retail = 6+8,
    /// outdoor = 2+3+4; factor = share(hour) / mean share over the day.
    pub fn from_nhaps_json(text: &str, source: &str) -> Result<Self, InputError> {
        let v: Value = serde_json::from_str(text)
            .map_err(|e| InputError::syntax(source, e.line(), e.column(), e.to_string()))?;
        let groups: [&[&str]; 4] = [&["0", "1"], &["5", "7", "9"], &["6", "8"], &["2", "3", "4"]];
        let mut share = [[0.0f64; 4]; 24];
        for (h, row) in share.iter_mut().enumerate() {
            let key = format!("{h:02}00");
            let obj = v
                .get(&key)
                .ok_or_else(|| InputError::field(source, &key, "missing hour"))?;
            for (g, cats) in groups.iter().enumerate() {
                for c in *cats {
                    let x = obj
                        .get(*c)
                        .and_then(Value::as_f64)
                        .filter(|x| x.is_finite() && *x >= 0.0);
                    row[g] += x.ok_or_else(|| {
                        InputError::field(
                            source,
                            format!("{key}.{c}"),
                            "expected a share in [0, 1]",
                        )
                    })?;
                }
            }
        }
        let mut factors = [[1.0; 4]; 24];
        for g in 0..4 {
            let mean = share.iter().map(|r| r[g]).sum::<f64>() / 24.0;
            for h in 0..24 {
                factors[h][g] = if mean > 0.0 { share[h][g] / mean } else { 1.0 };
            }
        }
        Ok(Self { factors })
    }

    /// Factor at a fractional hour (linear between whole hours, wrapping at midnight).
    pub fn factor(&self, group: PopGroup, hour: f64) -> f64 {
        let h = hour.rem_euclid(24.0);
        let h0 = h.floor() as usize % 24;
        let h1 = (h0 + 1) % 24;
        let t = h - h.floor();
        let g = group as usize;
        self.factors[h0][g] * (1.0 - t) + self.factors[h1][g] * t
    }

    /// The four factors at `hour`, indexed by `PopGroup as usize`.
    pub fn factors_at(&self, hour: f64) -> [f64; 4] {
        PopGroup::ALL.map(|g| self.factor(g, hour))
    }
}

impl Default for TimeProfile {
    fn default() -> Self {
        Self::nhaps_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ASC: &str = "ncols 3\nnrows 2\nxllcorner 10.0\nyllcorner 20.0\ncellsize 0.5\nNODATA_value -9999\n1 2 3\n4 -9999 6\n";

    #[test]
    fn esri_ascii_with_units() {
        let r = DensityRaster::from_esri_ascii(ASC, "p.asc", DensityUnit::PerKm2).unwrap();
        assert_eq!((r.ncols, r.nrows), (3, 2));
        assert_eq!(r.bounds(), (10.0, 20.0, 11.5, 21.0));
        // Top-left pixel (north row) is 1 per km2.
        assert_eq!(r.sample(10.1, 20.9), Some(1e-6));
        assert_eq!(r.sample(11.4, 20.1), Some(6e-6));
        assert_eq!(r.sample(10.7, 20.2), None); // no data
        assert_eq!(r.sample(9.9, 20.5), None); // outside
        let r = DensityRaster::from_esri_ascii(
            &ASC.replace("xllcorner 10.0", "xllcenter 10.25"),
            "p.asc",
            DensityUnit::PerHa,
        )
        .unwrap();
        assert_eq!(r.west, 10.0);
        assert_eq!(r.sample(10.1, 20.9), Some(1e-4));
    }

    #[test]
    fn esri_ascii_rows_headers_and_infinities() {
        let err = |text: &str| {
            DensityRaster::from_esri_ascii(text, "p.asc", DensityUnit::PerKm2)
                .unwrap_err()
                .to_string()
        };
        assert_eq!(
            err(&ASC.replace("1 2 3\n4 -9999 6", "1 2 3 4\n-9999 6")),
            "p.asc: line 7, column 1: 4 values on this row, the header says ncols 3"
        );
        assert_eq!(
            err(&ASC.replace("4 -9999 6", "4 inf 6")),
            "p.asc: line 8, column 2: infinite population density \"inf\" (no-data is NaN or NODATA_value)"
        );
        assert_eq!(
            err(&ASC.replace("NODATA_value", "NODATA_valu")),
            "p.asc: line 6, column 1: unknown header `nodata_valu`: expected one of ncols, nrows, \
             xllcorner, xllcenter, yllcorner, yllcenter, cellsize, nodata_value"
        );
        assert_eq!(
            err(&ASC.replace("cellsize 0.5\n", "cellsize 0.5\nncols 3\n")),
            "p.asc: line 6, column 1: header `ncols` repeated (first on line 1)"
        );
        // A data row that starts with NaN is data, and a byte-order mark is skipped.
        let r = DensityRaster::from_esri_ascii(
            &format!("\u{feff}{}", ASC.replace("1 2 3", "nan 2 3")),
            "p.asc",
            DensityUnit::PerKm2,
        )
        .unwrap();
        assert_eq!(r.sample(10.1, 20.9), None);
        assert_eq!(r.sample(11.4, 20.1), Some(6e-6));
    }

    #[test]
    fn esri_ascii_errors() {
        let e = DensityRaster::from_esri_ascii(
            &ASC.replace("4 -9999 6", "4 x 6"),
            "p.asc",
            DensityUnit::PerM2,
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "p.asc: line 8, column 2: not a number: \"x\""
        );
        let e = DensityRaster::from_esri_ascii(
            &ASC.replace("4 -9999 6\n", ""),
            "p.asc",
            DensityUnit::PerM2,
        )
        .unwrap_err();
        assert!(e.to_string().contains("expected 6 values"), "{e}");
        let e = DensityRaster::from_esri_ascii(
            &ASC.replace("cellsize 0.5\n", ""),
            "p.asc",
            DensityUnit::PerM2,
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "p.asc: field `cellsize`: missing from the ESRI ASCII header"
        );
        let e = DensityUnit::parse("people_per_acre", "city.toml", "population.unit").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("city.toml: field `population.unit`: unknown population density unit")
        );
    }

    #[test]
    fn geotiff_written_with_the_encoder_reads_back() {
        use tiff::encoder::{TiffEncoder, colortype};
        use tiff::tags::Tag;
        let mut buf = std::io::Cursor::new(Vec::new());
        {
            let mut enc = TiffEncoder::new(&mut buf).unwrap();
            let mut img = enc.new_image::<colortype::Gray32Float>(4, 3).unwrap();
            img.encoder()
                .write_tag(Tag::ModelPixelScaleTag, &[0.001f64, 0.002, 0.0][..])
                .unwrap();
            img.encoder()
                .write_tag(
                    Tag::ModelTiepointTag,
                    &[0.0f64, 0.0, 0.0, 7.0, 45.006, 0.0][..],
                )
                .unwrap();
            img.encoder().write_tag(Tag::GdalNodata, "-1").unwrap();
            let data: Vec<f32> = (0..12)
                .map(|i| if i == 5 { -1.0 } else { i as f32 * 100.0 })
                .collect();
            img.write_data(&data).unwrap();
        }
        let bytes = buf.into_inner();
        let r = DensityRaster::from_geotiff(&bytes, "p.tif", DensityUnit::PerKm2).unwrap();
        assert_eq!((r.ncols, r.nrows), (4, 3));
        assert!((r.west - 7.0).abs() < 1e-12 && (r.north - 45.006).abs() < 1e-12);
        let (_, s, e, _) = r.bounds();
        assert!((s - 45.0).abs() < 1e-12 && (e - 7.004).abs() < 1e-12);
        // Pixel (row 2, col 3) = 11 -> 1100 per km2.
        assert!((r.sample(7.0035, 45.001).unwrap() - 1100e-6).abs() < 1e-12);
        assert_eq!(r.sample(7.0015, 45.003), None); // row 1, col 1 = no data
        let e =
            DensityRaster::from_geotiff(&bytes[..40], "p.tif", DensityUnit::PerKm2).unwrap_err();
        assert!(e.to_string().starts_with("p.tif: field"), "{e}");
    }

    /// A 2 x 1 Gray32Float GeoTIFF with the given pixel scale and pixels.
    fn small_geotiff(scale: [f64; 3], data: [f32; 2]) -> Vec<u8> {
        use tiff::encoder::{TiffEncoder, colortype};
        use tiff::tags::Tag;
        let mut buf = std::io::Cursor::new(Vec::new());
        {
            let mut enc = TiffEncoder::new(&mut buf).unwrap();
            let mut img = enc.new_image::<colortype::Gray32Float>(2, 1).unwrap();
            img.encoder()
                .write_tag(Tag::ModelPixelScaleTag, &scale[..])
                .unwrap();
            img.encoder()
                .write_tag(
                    Tag::ModelTiepointTag,
                    &[0.0f64, 0.0, 0.0, 7.0, 45.0, 0.0][..],
                )
                .unwrap();
            img.write_data(&data).unwrap();
        }
        buf.into_inner()
    }

    #[test]
    fn geotiff_infinities_are_errors_not_no_data() {
        let read = |b: &[u8]| DensityRaster::from_geotiff(b, "p.tif", DensityUnit::PerKm2);
        assert!(read(&small_geotiff([0.001, 0.001, 0.0], [1.0, f32::NAN])).is_ok());
        assert_eq!(
            read(&small_geotiff([0.001, 0.001, 0.0], [1.0, f32::INFINITY]))
                .unwrap_err()
                .to_string(),
            "p.tif: field `(image data)`: infinite population density at row 0, column 1 \
             (no-data is NaN or GDAL_NODATA)"
        );
        let e = read(&small_geotiff([f64::INFINITY, 0.001, 0.0], [1.0, 2.0]))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("p.tif: field `ModelPixelScaleTag`: expected positive"),
            "{e}"
        );
    }

    #[test]
    fn csv_table_and_errors() {
        let text = "code,population,area,density\nE1,100,2,50\nE2,10,1,10\n";
        let t = PopulationTable::from_csv(text, "t.csv", "code", "density", DensityUnit::PerHa)
            .unwrap();
        assert_eq!(t.density_per_m2["E1"], 50e-4);
        let e = PopulationTable::from_csv(text, "t.csv", "code", "dens", DensityUnit::PerHa)
            .unwrap_err();
        assert!(
            e.to_string()
                .starts_with("t.csv: field `dens`: no such column"),
            "{e}"
        );
        let e = PopulationTable::from_csv(
            &text.replace(",10\n", ",-1\n"),
            "t.csv",
            "code",
            "density",
            DensityUnit::PerHa,
        )
        .unwrap_err();
        assert!(e.to_string().starts_with("t.csv: line 3, column 4"), "{e}");
    }

    #[test]
    fn nhaps_profile() {
        let p = TimeProfile::nhaps_default();
        // Residential share at 03:00 is 0.97 (0.96 + 0.01); its daily mean is well below.
        assert!(p.factor(PopGroup::Residential, 3.0) > 1.3);
        assert!(p.factor(PopGroup::Work, 10.0) > 2.0);
        assert!(p.factor(PopGroup::Work, 3.0) < 0.3);
        // Daily means are 1 by construction.
        for g in PopGroup::ALL {
            let m: f64 = (0..24).map(|h| p.factor(g, h as f64)).sum::<f64>() / 24.0;
            assert!((m - 1.0).abs() < 1e-12);
        }
        let half = p.factor(PopGroup::Outdoor, 7.5);
        let (a, b) = (
            p.factor(PopGroup::Outdoor, 7.0),
            p.factor(PopGroup::Outdoor, 8.0),
        );
        assert!((half - (a + b) / 2.0).abs() < 1e-12);
        assert_eq!(
            p.factor(PopGroup::Retail, 24.0),
            p.factor(PopGroup::Retail, 0.0)
        );
    }
}
