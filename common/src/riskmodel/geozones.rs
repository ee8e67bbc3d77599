//! No-fly zones from EUROCAE ED-269 geozone JSON (both wrappers: `{"features": [...]}` and
//! the Swiss CIS `{"UASZoneList": [...]}`), ED-318 GeoJSON (vertical limits in a
//! `geometry.layer` member) and plain GeoJSON polygons. All coordinates are `[lon, lat]`.
//!
//! Numbers may be JSON strings (`"0"`) or null (no limit); `uomDimensions` `FT` is converted
//! to metres. A zone applies at the flight altitude when `lower <= altitude <= upper`.

use serde_json::Value;

use super::InputError;
use crate::geo::LatLon;

/// Horizontal shape of a zone.
#[derive(Debug, Clone, PartialEq)]
pub enum ZoneShape {
    /// Outer ring first, then holes.
    Polygon(Vec<Vec<LatLon>>),
    Circle {
        center: LatLon,
        radius_m: f64,
    },
}

/// Vertical datum of a limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VerticalRef {
    Agl,
    Amsl,
}

/// One zone.
#[derive(Debug, Clone, PartialEq)]
pub struct GeoZone {
    pub id: String,
    pub name: Option<String>,
    /// `PROHIBITED`, `REQ_AUTHORISATION`, `CONDITIONAL`, `NO_RESTRICTION`, or `None` (plain
    /// GeoJSON: a no-fly polygon).
    pub restriction: Option<String>,
    /// Lower limit (m), `None` = ground.
    pub lower_m: Option<f64>,
    pub lower_ref: VerticalRef,
    /// Upper limit (m), `None` = unlimited.
    pub upper_m: Option<f64>,
    pub upper_ref: VerticalRef,
    pub shapes: Vec<ZoneShape>,
}

impl GeoZone {
    /// True when the zone restricts flight: anything but `NO_RESTRICTION`.
    pub fn restricts(&self) -> bool {
        !self
            .restriction
            .as_deref()
            .is_some_and(|r| r.eq_ignore_ascii_case("NO_RESTRICTION"))
    }

    /// True when the flight altitude (m above ground) lies within the vertical limits.
    /// AMSL limits are converted with the ground elevation (m AMSL) of the map.
    pub fn applies_at(&self, altitude_agl_m: f64, ground_amsl_m: f64) -> bool {
        let to_agl = |v: f64, r: VerticalRef| match r {
            VerticalRef::Agl => v,
            VerticalRef::Amsl => v - ground_amsl_m,
        };
        let lo = self
            .lower_m
            .map_or(f64::NEG_INFINITY, |v| to_agl(v, self.lower_ref));
        let hi = self
            .upper_m
            .map_or(f64::INFINITY, |v| to_agl(v, self.upper_ref));
        lo <= altitude_agl_m && altitude_agl_m <= hi
    }
}

fn num(v: &Value) -> Option<f64> {
    match v {
        Value::Number(n) => n.as_f64(),
        Value::String(s) => s.trim().parse().ok(),
        _ => None,
    }
}

/// A limit field: absent or null = `None`; a number or numeric string = `Some`; anything else
/// is an error naming the field.
fn limit(obj: &Value, key: &str, path: &str, source: &str) -> Result<Option<f64>, InputError> {
    match obj.get(key) {
        None | Some(Value::Null) => Ok(None),
        Some(v) => match num(v) {
            Some(x) if x.is_finite() => Ok(Some(x)),
            _ => Err(InputError::field(
                source,
                format!("{path}.{key}"),
                format!("expected a number, got {v}"),
            )),
        },
    }
}

fn vref(obj: &Value, key: &str, path: &str, source: &str) -> Result<VerticalRef, InputError> {
    match obj.get(key).and_then(Value::as_str) {
        None => Ok(VerticalRef::Agl),
        Some(s) if s.eq_ignore_ascii_case("AGL") || s.eq_ignore_ascii_case("SFC") => {
            Ok(VerticalRef::Agl)
        }
        Some(s)
            if s.eq_ignore_ascii_case("AMSL")
                || s.eq_ignore_ascii_case("MSL")
                || s.eq_ignore_ascii_case("WGS84") =>
        {
            Ok(VerticalRef::Amsl)
        }
        Some(s) => Err(InputError::field(
            source,
            format!("{path}.{key}"),
            format!("unknown vertical reference {s:?} (expected AGL or AMSL)"),
        )),
    }
}

fn uom_factor(obj: &Value, key: &str, path: &str, source: &str) -> Result<f64, InputError> {
    match obj.get(key).and_then(Value::as_str) {
        None => Ok(1.0),
        Some(s) if s.eq_ignore_ascii_case("M") => Ok(1.0),
        Some(s) if s.eq_ignore_ascii_case("FT") => Ok(0.3048),
        Some(s) => Err(InputError::field(
            source,
            format!("{path}.{key}"),
            format!("unknown unit {s:?} (expected M or FT)"),
        )),
    }
}

fn position(v: &Value, path: &str, source: &str) -> Result<LatLon, InputError> {
    let arr = v.as_array().filter(|a| a.len() >= 2);
    let (lon, lat) = match arr {
        Some(a) => (num(&a[0]), num(&a[1])),
        None => (None, None),
    };
    match (lon, lat) {
        (Some(lon), Some(lat))
            if (-180.0..=180.0).contains(&lon) && (-90.0..=90.0).contains(&lat) =>
        {
            Ok(LatLon {
                lat_deg: lat,
                lon_deg: lon,
            })
        }
        _ => Err(InputError::field(
            source,
            path,
            format!("expected a [lon, lat] position in degrees, got {v}"),
        )),
    }
}

fn rings(v: &Value, path: &str, source: &str) -> Result<Vec<Vec<LatLon>>, InputError> {
    let arr = v
        .as_array()
        .ok_or_else(|| InputError::field(source, path, "expected an array of linear rings"))?;
    let mut out = Vec::new();
    for (i, r) in arr.iter().enumerate() {
        let rp = format!("{path}[{i}]");
        let pts = r
            .as_array()
            .ok_or_else(|| InputError::field(source, &rp, "expected an array of positions"))?;
        let ring: Vec<LatLon> = pts
            .iter()
            .enumerate()
            .map(|(j, p)| position(p, &format!("{rp}[{j}]"), source))
            .collect::<Result<_, _>>()?;
        if ring.len() < 3 {
            return Err(InputError::field(
                source,
                rp,
                format!("a ring needs at least 3 positions, got {}", ring.len()),
            ));
        }
        out.push(ring);
    }
    if out.is_empty() {
        return Err(InputError::field(source, path, "polygon without rings"));
    }
    Ok(out)
}

/// A GeoJSON geometry (Polygon, MultiPolygon; ED-269 also Circle).
fn shapes(g: &Value, path: &str, source: &str) -> Result<Vec<ZoneShape>, InputError> {
    let ty = g.get("type").and_then(Value::as_str).ok_or_else(|| {
        InputError::field(source, format!("{path}.type"), "missing geometry type")
    })?;
    let coords = || {
        g.get("coordinates")
            .ok_or_else(|| InputError::field(source, format!("{path}.coordinates"), "missing"))
    };
    match ty {
        "Polygon" => Ok(vec![ZoneShape::Polygon(rings(
            coords()?,
            &format!("{path}.coordinates"),
            source,
        )?)]),
        "MultiPolygon" => {
            let arr = coords()?.as_array().ok_or_else(|| {
                InputError::field(
                    source,
                    format!("{path}.coordinates"),
                    "expected an array of polygons",
                )
            })?;
            arr.iter()
                .enumerate()
                .map(|(i, p)| {
                    Ok(ZoneShape::Polygon(rings(
                        p,
                        &format!("{path}.coordinates[{i}]"),
                        source,
                    )?))
                })
                .collect()
        }
        "Circle" => {
            let center = position(
                g.get("center").unwrap_or(&Value::Null),
                &format!("{path}.center"),
                source,
            )?;
            let radius = g
                .get("radius")
                .and_then(num)
                .filter(|r| r.is_finite() && *r > 0.0);
            let radius_m = radius.ok_or_else(|| {
                InputError::field(
                    source,
                    format!("{path}.radius"),
                    "expected a positive radius in metres",
                )
            })?;
            Ok(vec![ZoneShape::Circle { center, radius_m }])
        }
        other => Err(InputError::field(
            source,
            format!("{path}.type"),
            format!("unsupported geometry type {other:?} (Polygon, MultiPolygon or Circle)"),
        )),
    }
}

fn text_of(v: Option<&Value>) -> Option<String> {
    match v? {
        Value::String(s) => Some(s.clone()),
        // ED-318 multilingual names: prefer English.
        Value::Array(a) => a
            .iter()
            .find(|x| {
                x.get("lang")
                    .and_then(Value::as_str)
                    .is_some_and(|l| l.starts_with("en"))
            })
            .or_else(|| a.first())
            .and_then(|x| x.get("text"))
            .and_then(Value::as_str)
            .map(str::to_string),
        _ => None,
    }
}

/// One ED-269 `UASZoneVersion`.
fn ed269_zone(z: &Value, path: &str, source: &str) -> Result<GeoZone, InputError> {
    let id = z
        .get("identifier")
        .and_then(Value::as_str)
        .map(str::to_string)
        .unwrap_or_else(|| path.to_string());
    let geoms = z.get("geometry").and_then(Value::as_array).ok_or_else(|| {
        InputError::field(
            source,
            format!("{path}.geometry"),
            "expected an array of volumes",
        )
    })?;
    if geoms.is_empty() {
        return Err(InputError::field(
            source,
            format!("{path}.geometry"),
            "no volume",
        ));
    }
    let restriction = z
        .get("restriction")
        .and_then(Value::as_str)
        .map(str::to_string);
    let name = text_of(z.get("name"));
    // ED-269 allows several volumes with their own limits; the zone is split per volume.
    let mut zones = Vec::new();
    for (i, g) in geoms.iter().enumerate() {
        let gp = format!("{path}.geometry[{i}]");
        let f = uom_factor(g, "uomDimensions", &gp, source)?;
        let hp = g.get("horizontalProjection").ok_or_else(|| {
            InputError::field(source, format!("{gp}.horizontalProjection"), "missing")
        })?;
        zones.push(GeoZone {
            id: id.clone(),
            name: name.clone(),
            restriction: restriction.clone(),
            lower_m: limit(g, "lowerLimit", &gp, source)?.map(|v| v * f),
            lower_ref: vref(g, "lowerVerticalReference", &gp, source)?,
            upper_m: limit(g, "upperLimit", &gp, source)?.map(|v| v * f),
            upper_ref: vref(g, "upperVerticalReference", &gp, source)?,
            shapes: shapes(hp, &format!("{gp}.horizontalProjection"), source)?,
        });
        if let Some(z) = zones.last() {
            check_limits(z, &gp, source)?;
        }
    }
    // Merge volumes with identical limits back into one zone.
    let mut first = zones.remove(0);
    for z in zones {
        if z.lower_m == first.lower_m && z.upper_m == first.upper_m {
            first.shapes.extend(z.shapes);
        } else {
            // Different limits: keep the union of the vertical range (conservative).
            first.lower_m = match (first.lower_m, z.lower_m) {
                (Some(a), Some(b)) => Some(a.min(b)),
                _ => None,
            };
            first.upper_m = match (first.upper_m, z.upper_m) {
                (Some(a), Some(b)) => Some(a.max(b)),
                _ => None,
            };
            first.shapes.extend(z.shapes);
        }
    }
    Ok(first)
}

/// A GeoJSON / ED-318 feature.
fn geojson_feature(f: &Value, path: &str, source: &str) -> Result<GeoZone, InputError> {
    let g = f
        .get("geometry")
        .filter(|g| !g.is_null())
        .ok_or_else(|| InputError::field(source, format!("{path}.geometry"), "missing"))?;
    let props = f.get("properties").cloned().unwrap_or(Value::Null);
    let id = props
        .get("identifier")
        .or_else(|| props.get("id"))
        .or_else(|| f.get("id"))
        .and_then(|v| {
            v.as_str()
                .map(str::to_string)
                .or_else(|| v.as_i64().map(|n| n.to_string()))
        })
        .unwrap_or_else(|| path.to_string());
    let mut zone = GeoZone {
        id,
        name: text_of(props.get("name")),
        restriction: props
            .get("restriction")
            .or_else(|| props.get("type"))
            .and_then(Value::as_str)
            .map(str::to_string),
        lower_m: None,
        lower_ref: VerticalRef::Agl,
        upper_m: None,
        upper_ref: VerticalRef::Agl,
        shapes: shapes(g, &format!("{path}.geometry"), source)?,
    };
    if let Some(layer) = g.get("layer").filter(|l| l.is_object()) {
        // ED-318 vertical layer.
        let lp = format!("{path}.geometry.layer");
        let f = uom_factor(layer, "uom", &lp, source)?;
        zone.lower_m = limit(layer, "lower", &lp, source)?.map(|v| v * f);
        zone.upper_m = limit(layer, "upper", &lp, source)?.map(|v| v * f);
        zone.lower_ref = vref(layer, "lowerReference", &lp, source)?;
        zone.upper_ref = vref(layer, "upperReference", &lp, source)?;
    } else if props.is_object() {
        let pp = format!("{path}.properties");
        zone.lower_m = limit(&props, "lower_m", &pp, source)?;
        zone.upper_m = limit(&props, "upper_m", &pp, source)?;
    }
    check_limits(&zone, path, source)?;
    Ok(zone)
}

/// A zone whose lower limit lies above its upper one (in the same datum) covers no height:
/// applying it would silently drop a no-fly area that its author meant, so it is an error.
fn check_limits(z: &GeoZone, path: &str, source: &str) -> Result<(), InputError> {
    match (z.lower_m, z.upper_m) {
        (Some(l), Some(u)) if z.lower_ref == z.upper_ref && l > u => Err(InputError::field(
            source,
            path.to_string(),
            format!("lower limit {l} m lies above upper limit {u} m"),
        )),
        _ => Ok(()),
    }
}

/// Parses a geozone document in any of the supported forms.
pub fn parse_geozones(text: &str, source: &str) -> Result<Vec<GeoZone>, InputError> {
    // Editors on Windows save a byte-order mark, which is no JSON.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let doc: Value = serde_json::from_str(text)
        .map_err(|e| InputError::syntax(source, e.line(), e.column(), e.to_string()))?;
    let list = |key: &str| doc.get(key).and_then(Value::as_array);
    let ty = doc.get("type").and_then(Value::as_str);
    match ty {
        Some("FeatureCollection") => {
            let feats = list("features").ok_or_else(|| {
                InputError::field(source, "features", "expected an array of features")
            })?;
            feats
                .iter()
                .enumerate()
                .map(|(i, f)| geojson_feature(f, &format!("features[{i}]"), source))
                .collect()
        }
        Some("Feature") => Ok(vec![geojson_feature(&doc, "feature", source)?]),
        Some("Polygon" | "MultiPolygon") => Ok(vec![GeoZone {
            id: "polygon".into(),
            name: None,
            restriction: None,
            lower_m: None,
            lower_ref: VerticalRef::Agl,
            upper_m: None,
            upper_ref: VerticalRef::Agl,
            shapes: shapes(&doc, "geometry", source)?,
        }]),
        // ED-269 documents have no GeoJSON `type`; one that is there but unknown is a typo,
        // and reading the file as ED-269 would blame a field that was never meant as one.
        Some(t) if list("UASZoneList").is_none() && list("GeoZones").is_none() => {
            Err(InputError::field(
                source,
                "type",
                format!(
                    "unknown GeoJSON type {t:?}: expected FeatureCollection, Feature, Polygon or \
                     MultiPolygon"
                ),
            ))
        }
        _ => {
            let (key, zones) = if let Some(z) = list("UASZoneList") {
                ("UASZoneList", z)
            } else if let Some(z) = list("features") {
                ("features", z)
            } else if let Some(z) = list("GeoZones") {
                ("GeoZones", z)
            } else {
                return Err(InputError::field(
                    source,
                    "(root)",
                    "not a geozone document: expected an ED-269 `UASZoneList` or `features` \
                     array, or a GeoJSON FeatureCollection",
                ));
            };
            zones
                .iter()
                .enumerate()
                .map(|(i, z)| ed269_zone(z, &format!("{key}[{i}]"), source))
                .collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ED269_FEATURES: &str = r#"{"title": "t", "features": [
      {"identifier": "Z1", "country": "LUX", "restriction": "PROHIBITED",
       "geometry": [{"uomDimensions": "FT", "lowerLimit": 0, "lowerVerticalReference": "AGL",
         "upperLimit": "400", "upperVerticalReference": "AGL",
         "horizontalProjection": {"type": "Circle", "center": [6.1, 49.6], "radius": 500}}]}
    ]}"#;

    #[test]
    fn a_misspelled_geojson_type_is_named() {
        let gj = r#"{"type": "FeatureColection", "features": []}"#;
        assert_eq!(
            parse_geozones(gj, "z.geojson").unwrap_err().to_string(),
            "z.geojson: field `type`: unknown GeoJSON type \"FeatureColection\": expected \
             FeatureCollection, Feature, Polygon or MultiPolygon"
        );
    }

    #[test]
    fn a_zone_with_its_lower_limit_above_its_upper_is_an_error() {
        let gj = r#"{"type": "FeatureCollection", "features": [{"type": "Feature",
          "properties": {"id": "Z", "lower_m": 200, "upper_m": 100},
          "geometry": {"type": "Polygon", "coordinates": [[[7, 45], [7.001, 45], [7.001, 45.001], [7, 45]]]}}]}"#;
        assert_eq!(
            parse_geozones(gj, "z.geojson").unwrap_err().to_string(),
            "z.geojson: field `features[0]`: lower limit 200 m lies above upper limit 100 m"
        );
        let ok = gj.replace("\"lower_m\": 200", "\"lower_m\": 50");
        assert_eq!(parse_geozones(&ok, "z.geojson").unwrap().len(), 1);
        // A byte-order mark before the JSON is skipped.
        let bom = format!("\u{feff}{ok}");
        assert_eq!(parse_geozones(&bom, "z.geojson").unwrap().len(), 1);
        let ed = ED269_FEATURES.replace("\"lowerLimit\": 0", "\"lowerLimit\": 500");
        let e = parse_geozones(&ed, "lux.json").unwrap_err().to_string();
        assert!(
            e.contains("lower limit 152.4 m lies above upper limit 121.92"),
            "{e}"
        );
    }

    #[test]
    fn ed269_features_wrapper_and_feet() {
        let z = parse_geozones(ED269_FEATURES, "lux.json").unwrap();
        assert_eq!(z.len(), 1);
        assert_eq!(z[0].id, "Z1");
        assert!((z[0].upper_m.unwrap() - 121.92).abs() < 1e-9);
        assert!(z[0].applies_at(60.0, 0.0));
        assert!(!z[0].applies_at(130.0, 0.0));
        match &z[0].shapes[0] {
            ZoneShape::Circle { center, radius_m } => {
                assert_eq!(center.lon_deg, 6.1);
                assert_eq!(*radius_m, 500.0);
            }
            s => panic!("{s:?}"),
        }
    }

    #[test]
    fn plain_geojson_and_errors() {
        let g = r#"{"type": "Polygon", "coordinates": [[[7.0, 45.0], [7.1, 45.0], [7.1, 45.1], [7.0, 45.0]]]}"#;
        let z = parse_geozones(g, "p.geojson").unwrap();
        assert!(z[0].restricts() && z[0].applies_at(1000.0, 0.0));
        let bad = g.replace("[7.1, 45.1]", "[7.1]");
        let e = parse_geozones(&bad, "p.geojson").unwrap_err();
        assert_eq!(
            e.to_string(),
            "p.geojson: field `geometry.coordinates[0][2]`: expected a [lon, lat] position in degrees, got [7.1]"
        );
        let e = parse_geozones("{\"features\": [", "trunc.json").unwrap_err();
        assert!(matches!(e, InputError::Syntax { line: 1, .. }), "{e:?}");
        let e = parse_geozones("{\"foo\": 1}", "x.json").unwrap_err();
        assert!(e.to_string().contains("not a geozone document"));
        let e =
            parse_geozones(&ED269_FEATURES.replace("\"FT\"", "\"NM\""), "lux.json").unwrap_err();
        assert!(
            e.to_string()
                .contains("features[0].geometry[0].uomDimensions"),
            "{e}"
        );
        let e =
            parse_geozones(&ED269_FEATURES.replace("\"400\"", "\"high\""), "lux.json").unwrap_err();
        assert!(e.to_string().contains("upperLimit"), "{e}");
    }

    #[test]
    fn no_restriction_is_ignored() {
        let t = ED269_FEATURES.replace("PROHIBITED", "NO_RESTRICTION");
        assert!(!parse_geozones(&t, "x").unwrap()[0].restricts());
    }
}
