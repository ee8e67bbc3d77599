//! OpenStreetMap XML (`.osm`) reader: the features the risk-map needs, as WGS84 rings.
//!
//! - buildings: closed ways and multipolygon relations tagged `building=*`, with `height` or
//!   `building:levels` when present;
//! - ground areas: `landuse`, `leisure`, `natural`, `amenity=parking`, `area:highway`;
//! - roads: ways tagged `highway=*` (not areas) as polylines.
//!
//! Features that cannot be built (a way whose nodes are missing from the extract, a
//! relation whose member ways are not in the file, an unclosed building) are skipped with a
//! warning naming the OSM id; they are common in clipped extracts.

use std::collections::BTreeMap;

use super::InputError;
use crate::geo::LatLon;

/// The `<bounds>` element.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatLonBox {
    pub min_lat: f64,
    pub min_lon: f64,
    pub max_lat: f64,
    pub max_lon: f64,
}

/// An area feature (closed way or multipolygon relation).
#[derive(Debug, Clone, PartialEq)]
pub struct OsmArea {
    /// `w123` for a way, `r456` for a relation.
    pub id: String,
    pub tags: BTreeMap<String, String>,
    pub outer: Vec<Vec<LatLon>>,
    pub holes: Vec<Vec<LatLon>>,
}

impl OsmArea {
    pub fn tag(&self, k: &str) -> Option<&str> {
        self.tags.get(k).map(String::as_str)
    }
}

/// A road centre line.
#[derive(Debug, Clone, PartialEq)]
pub struct OsmRoad {
    pub id: String,
    pub highway: String,
    pub tags: BTreeMap<String, String>,
    pub nodes: Vec<LatLon>,
}

/// What an extract contains.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct OsmData {
    pub bounds: Option<LatLonBox>,
    pub buildings: Vec<OsmArea>,
    pub areas: Vec<OsmArea>,
    pub roads: Vec<OsmRoad>,
    pub warnings: Vec<String>,
}

impl OsmData {
    /// The `<bounds>` if present, else the bounding box of every node used by a feature.
    pub fn extent(&self) -> Option<LatLonBox> {
        if self.bounds.is_some() {
            return self.bounds;
        }
        let mut b: Option<LatLonBox> = None;
        let rings = self
            .buildings
            .iter()
            .chain(self.areas.iter())
            .flat_map(|a| a.outer.iter().chain(a.holes.iter()))
            .flatten()
            .chain(self.roads.iter().flat_map(|r| r.nodes.iter()));
        for p in rings {
            let bb = b.get_or_insert(LatLonBox {
                min_lat: p.lat_deg,
                min_lon: p.lon_deg,
                max_lat: p.lat_deg,
                max_lon: p.lon_deg,
            });
            bb.min_lat = bb.min_lat.min(p.lat_deg);
            bb.min_lon = bb.min_lon.min(p.lon_deg);
            bb.max_lat = bb.max_lat.max(p.lat_deg);
            bb.max_lon = bb.max_lon.max(p.lon_deg);
        }
        b
    }
}

/// Parses a length tag: `12`, `12.5 m`, `40 ft`, `12,5`. `None` when not a length.
pub fn parse_length_m(v: &str) -> Option<f64> {
    let s = v.trim().replace(',', ".");
    let (num, factor) = if let Some(x) = s.strip_suffix("ft") {
        (x.trim(), 0.3048)
    } else if let Some(x) = s.strip_suffix('m') {
        (x.trim(), 1.0)
    } else {
        (s.as_str(), 1.0)
    };
    let n: f64 = num.parse().ok()?;
    (n.is_finite() && n >= 0.0).then_some(n * factor)
}

fn attr_f64(
    node: roxmltree::Node,
    name: &str,
    source: &str,
    doc: &roxmltree::Document,
) -> Result<f64, InputError> {
    let pos = doc.text_pos_at(node.range().start);
    let v = node.attribute(name).ok_or_else(|| {
        InputError::syntax(
            source,
            pos.row as usize,
            pos.col as usize,
            format!("<{}> without attribute `{name}`", node.tag_name().name()),
        )
    })?;
    v.trim()
        .parse::<f64>()
        .ok()
        .filter(|x| x.is_finite())
        .ok_or_else(|| {
            InputError::syntax(
                source,
                pos.row as usize,
                pos.col as usize,
                format!(
                    "<{}> attribute `{name}` is not a number: {v:?}",
                    node.tag_name().name()
                ),
            )
        })
}

fn tags_of(node: roxmltree::Node) -> BTreeMap<String, String> {
    node.children()
        .filter(|c| c.has_tag_name("tag"))
        .filter_map(|c| Some((c.attribute("k")?.to_string(), c.attribute("v")?.to_string())))
        .collect()
}

fn is_area_tags(t: &BTreeMap<String, String>) -> bool {
    t.contains_key("landuse")
        || t.contains_key("leisure")
        || t.contains_key("natural")
        || t.contains_key("area:highway")
        || t.get("amenity").is_some_and(|v| v == "parking")
}

fn is_building(t: &BTreeMap<String, String>) -> bool {
    t.get("building").is_some_and(|v| v != "no")
}

/// Joins way pieces into closed rings (a multipolygon's outer or inner members).
fn stitch(mut pieces: Vec<Vec<i64>>) -> Option<Vec<Vec<i64>>> {
    let mut rings = Vec::new();
    while let Some(mut cur) = pieces.pop() {
        while cur.first() != cur.last() || cur.len() < 4 {
            let end = *cur.last()?;
            let pos = pieces
                .iter()
                .position(|p| p.first() == Some(&end) || p.last() == Some(&end))?;
            let mut next = pieces.swap_remove(pos);
            if next.first() != Some(&end) {
                next.reverse();
            }
            cur.extend_from_slice(&next[1..]);
        }
        rings.push(cur);
    }
    Some(rings)
}

/// Parses an OSM XML document. `source` names the file in errors and warnings.
pub fn parse_osm(text: &str, source: &str) -> Result<OsmData, InputError> {
    let doc = roxmltree::Document::parse(text).map_err(|e| {
        if matches!(
            e,
            roxmltree::Error::UnexpectedEndOfStream | roxmltree::Error::UnclosedRootNode
        ) {
            // Truncated file: point at its last line rather than at the start.
            let line = text.lines().count().max(1);
            let col = text.lines().last().map_or(0, |l| l.chars().count()) + 1;
            return InputError::syntax(source, line, col, format!("{e} (truncated file?)"));
        }
        let p = e.pos();
        InputError::syntax(source, p.row as usize, p.col as usize, e.to_string())
    })?;
    let root = doc.root_element();
    if root.tag_name().name() != "osm" {
        return Err(InputError::syntax(
            source,
            1,
            1,
            format!(
                "root element is <{}>, expected <osm>",
                root.tag_name().name()
            ),
        ));
    }
    let mut out = OsmData::default();
    let mut nodes: BTreeMap<i64, LatLon> = BTreeMap::new();
    let mut ways: BTreeMap<i64, (Vec<i64>, BTreeMap<String, String>)> = BTreeMap::new();
    let mut relations = Vec::new();
    for el in root.children().filter(|n| n.is_element()) {
        let id = || -> Result<i64, InputError> {
            let pos = doc.text_pos_at(el.range().start);
            el.attribute("id")
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| {
                    InputError::syntax(
                        source,
                        pos.row as usize,
                        pos.col as usize,
                        format!("<{}> without a numeric `id`", el.tag_name().name()),
                    )
                })
        };
        match el.tag_name().name() {
            "bounds" => {
                let b = LatLonBox {
                    min_lat: attr_f64(el, "minlat", source, &doc)?,
                    min_lon: attr_f64(el, "minlon", source, &doc)?,
                    max_lat: attr_f64(el, "maxlat", source, &doc)?,
                    max_lon: attr_f64(el, "maxlon", source, &doc)?,
                };
                // The bounds decide the map's extent: an impossible box would give a map of
                // one cell or of a billion, silently.
                let problem = if !(-90.0..=90.0).contains(&b.min_lat)
                    || !(-90.0..=90.0).contains(&b.max_lat)
                {
                    Some("minlat/maxlat must be in [-90, 90]")
                } else if !(-180.0..=180.0).contains(&b.min_lon)
                    || !(-180.0..=180.0).contains(&b.max_lon)
                {
                    Some("minlon/maxlon must be in [-180, 180]")
                } else if b.min_lat > b.max_lat || b.min_lon > b.max_lon {
                    Some("minlat must not exceed maxlat, nor minlon maxlon")
                } else {
                    None
                };
                if let Some(why) = problem {
                    let pos = doc.text_pos_at(el.range().start);
                    return Err(InputError::syntax(
                        source,
                        pos.row as usize,
                        pos.col as usize,
                        format!(
                            "<bounds minlat={} minlon={} maxlat={} maxlon={}>: {why}",
                            b.min_lat, b.min_lon, b.max_lat, b.max_lon
                        ),
                    ));
                }
                out.bounds = Some(b);
            }
            "node" => {
                let lat = attr_f64(el, "lat", source, &doc)?;
                let lon = attr_f64(el, "lon", source, &doc)?;
                if !((-90.0..=90.0).contains(&lat) && (-180.0..=180.0).contains(&lon)) {
                    let pos = doc.text_pos_at(el.range().start);
                    return Err(InputError::syntax(
                        source,
                        pos.row as usize,
                        pos.col as usize,
                        format!("node lat/lon out of range: {lat}, {lon}"),
                    ));
                }
                nodes.insert(
                    id()?,
                    LatLon {
                        lat_deg: lat,
                        lon_deg: lon,
                    },
                );
            }
            "way" => {
                let refs: Vec<i64> = el
                    .children()
                    .filter(|c| c.has_tag_name("nd"))
                    .filter_map(|c| c.attribute("ref")?.parse().ok())
                    .collect();
                ways.insert(id()?, (refs, tags_of(el)));
            }
            "relation" => relations.push((id()?, el)),
            _ => {}
        }
    }
    let resolve = |refs: &[i64]| -> Option<Vec<LatLon>> {
        refs.iter().map(|r| nodes.get(r).copied()).collect()
    };
    let mut used_as_member = std::collections::BTreeSet::new();
    for (rid, el) in &relations {
        let tags = tags_of(*el);
        if tags.get("type").map(String::as_str) != Some("multipolygon") {
            continue;
        }
        let building = is_building(&tags);
        if !building && !is_area_tags(&tags) {
            continue;
        }
        let mut outer = Vec::new();
        let mut inner = Vec::new();
        let mut missing = Vec::new();
        for m in el.children().filter(|c| c.has_tag_name("member")) {
            if m.attribute("type") != Some("way") {
                continue;
            }
            let Some(r) = m.attribute("ref").and_then(|v| v.parse::<i64>().ok()) else {
                continue;
            };
            match ways.get(&r) {
                Some((refs, _)) => {
                    used_as_member.insert(r);
                    if m.attribute("role") == Some("inner") {
                        inner.push(refs.clone());
                    } else {
                        outer.push(refs.clone());
                    }
                }
                None => missing.push(r),
            }
        }
        if !missing.is_empty() || outer.is_empty() {
            out.warnings.push(format!(
                "{source}: relation r{rid} skipped: member ways {missing:?} are not in the file"
            ));
            continue;
        }
        let rings = |pieces: Vec<Vec<i64>>| -> Option<Vec<Vec<LatLon>>> {
            stitch(pieces)?.iter().map(|r| resolve(r)).collect()
        };
        match (rings(outer), rings(inner)) {
            (Some(o), Some(h)) => {
                let area = OsmArea {
                    id: format!("r{rid}"),
                    tags,
                    outer: o,
                    holes: h,
                };
                if building {
                    out.buildings.push(area);
                } else {
                    out.areas.push(area);
                }
            }
            _ => out.warnings.push(format!(
                "{source}: relation r{rid} skipped: its rings do not close or nodes are missing"
            )),
        }
    }
    for (wid, (refs, tags)) in &ways {
        let building = is_building(tags);
        let area = is_area_tags(tags) || tags.get("area").is_some_and(|v| v == "yes");
        if let Some(hw) = tags.get("highway")
            && !area
        {
            // Clipped extracts lose the nodes beyond their bounds: keep every run of at least
            // two consecutive nodes that are present.
            let mut runs: Vec<Vec<LatLon>> = vec![Vec::new()];
            let mut missing = 0usize;
            for r in refs {
                match nodes.get(r) {
                    Some(p) => runs.last_mut().expect("non-empty").push(*p),
                    None => {
                        missing += 1;
                        runs.push(Vec::new());
                    }
                }
            }
            if missing > 0 {
                out.warnings.push(format!(
                    "{source}: way w{wid} (highway): {missing} of {} nodes missing from the file; \
                     the rest is kept",
                    refs.len()
                ));
            }
            let n = runs.iter().filter(|r| r.len() >= 2).count();
            for (k, pts) in runs.into_iter().filter(|r| r.len() >= 2).enumerate() {
                out.roads.push(OsmRoad {
                    id: if n > 1 {
                        format!("w{wid}.{k}")
                    } else {
                        format!("w{wid}")
                    },
                    highway: hw.clone(),
                    tags: tags.clone(),
                    nodes: pts,
                });
            }
            continue;
        }
        if !(building || area) {
            continue;
        }
        // A multipolygon's member way carries the geometry only, unless it is tagged itself.
        if used_as_member.contains(wid) && !building && !is_area_tags(tags) {
            continue;
        }
        let closed = refs.len() >= 4 && refs.first() == refs.last();
        if !closed {
            out.warnings.push(format!(
                "{source}: way w{wid} skipped: an area way must be closed ({} nodes)",
                refs.len()
            ));
            continue;
        }
        let Some(ring) = resolve(refs) else {
            out.warnings.push(format!(
                "{source}: way w{wid} skipped: nodes missing from the file"
            ));
            continue;
        };
        let a = OsmArea {
            id: format!("w{wid}"),
            tags: tags.clone(),
            outer: vec![ring],
            holes: vec![],
        };
        if building {
            out.buildings.push(a);
        } else {
            out.areas.push(a);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = r#"<?xml version="1.0"?>
<osm version="0.6">
  <bounds minlat="45.0" minlon="7.0" maxlat="45.001" maxlon="7.001"/>
  <node id="1" lat="45.0001" lon="7.0001"/>
  <node id="2" lat="45.0001" lon="7.0003"/>
  <node id="3" lat="45.0003" lon="7.0003"/>
  <node id="4" lat="45.0003" lon="7.0001"/>
  <node id="5" lat="45.0005" lon="7.0000"/>
  <node id="6" lat="45.0005" lon="7.0010"/>
  <way id="10"><nd ref="1"/><nd ref="2"/><nd ref="3"/><nd ref="4"/><nd ref="1"/>
    <tag k="building" v="yes"/><tag k="building:levels" v="3"/></way>
  <way id="11"><nd ref="5"/><nd ref="6"/><tag k="highway" v="residential"/></way>
  <way id="12"><nd ref="1"/><nd ref="99"/><nd ref="3"/><nd ref="1"/><tag k="building" v="house"/></way>
  <way id="13"><nd ref="1"/><nd ref="2"/><nd ref="3"/><tag k="building" v="house"/></way>
</osm>"#;

    #[test]
    fn reads_buildings_roads_and_warns() {
        let d = parse_osm(SMALL, "small.osm").unwrap();
        assert_eq!(d.buildings.len(), 1);
        assert_eq!(d.buildings[0].id, "w10");
        assert_eq!(d.buildings[0].tag("building:levels"), Some("3"));
        assert_eq!(d.buildings[0].outer[0].len(), 5);
        assert_eq!(d.roads.len(), 1);
        assert_eq!(d.roads[0].highway, "residential");
        assert_eq!(d.warnings.len(), 2, "{:?}", d.warnings);
        assert!(d.warnings.iter().any(|w| w.contains("w12")));
        assert!(d.warnings.iter().any(|w| w.contains("w13")));
        assert_eq!(d.extent().unwrap().max_lon, 7.001);
    }

    #[test]
    fn impossible_bounds_are_an_error_naming_the_line() {
        for (bounds, why) in [
            (
                r#"minlat="45.001" minlon="7.0" maxlat="45.0" maxlon="7.001""#,
                "minlat must not exceed maxlat, nor minlon maxlon",
            ),
            (
                r#"minlat="45.0" minlon="7.0" maxlat="100" maxlon="7.001""#,
                "minlat/maxlat must be in [-90, 90]",
            ),
            (
                r#"minlat="45.0" minlon="-181" maxlat="45.001" maxlon="7.001""#,
                "minlon/maxlon must be in [-180, 180]",
            ),
        ] {
            let text = SMALL.replace(
                r#"minlat="45.0" minlon="7.0" maxlat="45.001" maxlon="7.001""#,
                bounds,
            );
            let e = parse_osm(&text, "b.osm").unwrap_err().to_string();
            assert!(e.starts_with("b.osm: line 3, column 3: <bounds "), "{e}");
            assert!(e.ends_with(why), "{e}");
        }
    }

    #[test]
    fn malformed_xml_names_line() {
        let bad = SMALL.replace("<way id=\"11\">", "<way id=\"11\"");
        let e = parse_osm(&bad, "bad.osm").unwrap_err();
        match e {
            InputError::Syntax {
                source_name, line, ..
            } => {
                assert_eq!(source_name, "bad.osm");
                assert_eq!(line, 12);
            }
            other => panic!("{other:?}"),
        }
        let e = parse_osm(
            &SMALL.replace("lat=\"45.0003\" lon=\"7.0003\"", "lat=\"x\" lon=\"7.0003\""),
            "b.osm",
        )
        .unwrap_err();
        assert!(e.to_string().contains("b.osm: line 6"), "{e}");
        assert!(e.to_string().contains("`lat`"), "{e}");
        assert!(parse_osm("<gpx/>", "g.osm").is_err());
        let cut = &SMALL[..SMALL.find("<way id=\"12\"").unwrap()];
        let e = parse_osm(cut, "cut.osm").unwrap_err();
        assert!(e.to_string().starts_with("cut.osm: line 13"), "{e}");
    }

    #[test]
    fn lengths() {
        assert_eq!(parse_length_m("12"), Some(12.0));
        assert_eq!(parse_length_m("12.5 m"), Some(12.5));
        assert_eq!(parse_length_m("7,5"), Some(7.5));
        assert!((parse_length_m("10 ft").unwrap() - 3.048).abs() < 1e-12);
        assert_eq!(parse_length_m("tall"), None);
    }

    #[test]
    fn stitches_multipolygon_pieces() {
        let rings = stitch(vec![vec![1, 2, 3], vec![5, 4, 3], vec![5, 6, 1]]).unwrap();
        assert_eq!(rings.len(), 1);
        assert_eq!(rings[0].first(), rings[0].last());
        assert_eq!(rings[0].len(), 7);
        assert!(stitch(vec![vec![1, 2, 3]]).is_none());
    }
}
