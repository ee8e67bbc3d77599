//! The per-cell layers of a risk-map and their combination into a [`RiskGrid`].
//!
//! Layers (all row-major, top row first, like the grid):
//! - land use ([`LandUse`]): what is on the ground, from OSM or the built-in city;
//! - population density (people per m^2, daily mean), scaled at run time by the time-of-day
//!   factor of the cell's [`PopGroup`];
//! - sheltering factor `p_s` (Dalamagkidis scale, 0 = open ground ... 10 = industrial);
//! - building height (m): obstacles where `height + clearance > altitude`;
//! - no-fly flags (geozones that apply at the flight altitude).
//!
//! A cell's risk-cost is `normalize(P_crash * A_exp * (rho * P_f(p_s) + rho_crowd *
//! P_f(p_s,crowd)))`, forced to 1 on obstacles and no-fly cells (paper Sec. 2).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::InputError;
use super::casualty::{CasualtyModel, ModelParams};
use super::geozones::{GeoZone, ZoneShape};
use super::osm::{LatLonBox, OsmData, parse_length_m};
use super::population::{DensityRaster, PopGroup, PopulationTable, RasterCrs, TimeProfile};
use super::profile::UavProfile;
use super::raster::{Fill, GridShape, Polygon, fill_polygon};
use crate::geo::{GeoRef, LatLon};
use crate::grid::{MAX_CELL_SIZE_M, MIN_CELL_SIZE_M, Point, RiskGrid};

/// What is on the ground in a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum LandUse {
    Open = 0,
    Water,
    Street,
    Plaza,
    Park,
    Forest,
    /// Ground between buildings in built-up blocks (courtyards, gardens, parking).
    Yard,
    Residential,
    Commercial,
    Retail,
    Industrial,
}

impl LandUse {
    pub const ALL: [LandUse; 11] = [
        Self::Open,
        Self::Water,
        Self::Street,
        Self::Plaza,
        Self::Park,
        Self::Forest,
        Self::Yard,
        Self::Residential,
        Self::Commercial,
        Self::Retail,
        Self::Industrial,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Open => "open",
            Self::Water => "water",
            Self::Street => "street",
            Self::Plaza => "plaza",
            Self::Park => "park",
            Self::Forest => "forest",
            Self::Yard => "yard",
            Self::Residential => "residential",
            Self::Commercial => "commercial",
            Self::Retail => "retail",
            Self::Industrial => "industrial",
        }
    }

    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|l| l.name() == s)
    }

    /// Building land uses (people indoors).
    pub fn is_building(self) -> bool {
        matches!(
            self,
            Self::Residential | Self::Commercial | Self::Retail | Self::Industrial
        )
    }

    /// Whose daily rhythm the people here follow.
    pub fn pop_group(self) -> PopGroup {
        match self {
            Self::Residential | Self::Yard => PopGroup::Residential,
            Self::Commercial | Self::Industrial => PopGroup::Work,
            Self::Retail => PopGroup::Retail,
            _ => PopGroup::Outdoor,
        }
    }
}

/// Sheltering and default density of one land use.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LandUseParams {
    /// Dalamagkidis sheltering factor `p_s`.
    pub sheltering: f64,
    /// Daily-mean population density used when no population input covers the cell
    /// (people per m^2).
    pub density_per_m2: f64,
}

/// [`LandUseParams`] for every land use.
#[derive(Debug, Clone, PartialEq)]
pub struct LandUseTable {
    entries: [LandUseParams; 11],
    /// Buildings at least this tall get at least `high_rise_sheltering`.
    pub high_rise_m: f64,
    pub high_rise_sheltering: f64,
}

impl Default for LandUseTable {
    /// Sheltering on the 0-10 scale of the Dalamagkidis model, after the values used by
    /// UASriskSim and Primatesta et al. 2020 (open/plaza 0, parks 1, streets and sparse trees
    /// 2.5, houses 5, offices and high buildings 7.5, industrial 10). Densities are the
    /// built-in city's assumptions (see `docs/risk-model.md`).
    fn default() -> Self {
        let p = |sheltering, density_per_m2| LandUseParams {
            sheltering,
            density_per_m2,
        };
        Self {
            entries: [
                p(0.0, 0.002),  // open
                p(0.0, 0.0),    // water
                p(2.5, 0.02),   // street
                p(0.0, 0.05),   // plaza
                p(1.0, 0.01),   // park
                p(2.5, 0.001),  // forest
                p(2.5, 0.005),  // yard
                p(5.0, 0.03),   // residential
                p(7.5, 0.04),   // commercial
                p(5.0, 0.04),   // retail
                p(10.0, 0.005), // industrial
            ],
            high_rise_m: 20.0,
            high_rise_sheltering: 7.5,
        }
    }
}

/// One land use's override in a config file (`[land_use.street] sheltering = 2.0`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LandUseOverride {
    pub sheltering: Option<f64>,
    pub density_per_m2: Option<f64>,
}

impl LandUseTable {
    pub fn get(&self, lu: LandUse) -> LandUseParams {
        self.entries[lu as usize]
    }
    pub fn set(&mut self, lu: LandUse, p: LandUseParams) {
        self.entries[lu as usize] = p;
    }
    /// Applies config overrides; unknown names and negative values are errors.
    pub fn apply_overrides(
        &mut self,
        overrides: &BTreeMap<String, LandUseOverride>,
        source: &str,
    ) -> Result<(), InputError> {
        for (name, o) in overrides {
            let lu = LandUse::from_name(name).ok_or_else(|| {
                let names: Vec<_> = LandUse::ALL.iter().map(|l| l.name()).collect();
                InputError::field(
                    source,
                    format!("land_use.{name}"),
                    format!("unknown land use; expected one of {names:?}"),
                )
            })?;
            let mut p = self.get(lu);
            for (field, v, slot) in [
                ("sheltering", o.sheltering, &mut p.sheltering),
                ("density_per_m2", o.density_per_m2, &mut p.density_per_m2),
            ] {
                if let Some(v) = v {
                    if !(v.is_finite() && v >= 0.0) {
                        return Err(InputError::field(
                            source,
                            format!("land_use.{name}.{field}"),
                            format!("must be a non-negative number, got {v}"),
                        ));
                    }
                    *slot = v;
                }
            }
            self.set(lu, p);
        }
        Ok(())
    }
}

/// The layers of one map.
#[derive(Debug, Clone, PartialEq)]
pub struct Layers {
    pub shape: GridShape,
    pub geo: Option<GeoRef>,
    pub land_use: Vec<LandUse>,
    /// Daily-mean density (people per m^2).
    pub density: Vec<f32>,
    pub sheltering: Vec<f32>,
    pub building_height_m: Vec<f32>,
    pub no_fly: Vec<bool>,
}

impl Layers {
    /// All open ground, no people, nothing built.
    pub fn new(shape: GridShape, geo: Option<GeoRef>) -> Self {
        let n = shape.len();
        Self {
            shape,
            geo,
            land_use: vec![LandUse::Open; n],
            density: vec![0.0; n],
            sheltering: vec![0.0; n],
            building_height_m: vec![0.0; n],
            no_fly: vec![false; n],
        }
    }

    pub fn len(&self) -> usize {
        self.shape.len()
    }
    pub fn is_empty(&self) -> bool {
        self.shape.is_empty()
    }

    /// Sets density and sheltering of every cell from its land use (high buildings get at
    /// least the high-rise sheltering).
    pub fn derive_from_land_use(&mut self, table: &LandUseTable) {
        for i in 0..self.len() {
            let p = table.get(self.land_use[i]);
            let mut ps = p.sheltering;
            if self.land_use[i].is_building()
                && self.building_height_m[i] as f64 >= table.high_rise_m
            {
                ps = ps.max(table.high_rise_sheltering);
            }
            self.sheltering[i] = ps as f32;
            self.density[i] = p.density_per_m2 as f32;
        }
    }

    fn need_geo(&self, source: &str) -> Result<GeoRef, InputError> {
        self.geo.ok_or_else(|| {
            InputError::field(
                source,
                "(geo-reference)",
                "the map has no geo-reference, so WGS84 coordinates cannot be placed on it",
            )
        })
    }

    /// Number of obstacle cells at `params` (building taller than the flight altitude).
    pub fn obstacle_count(&self, params: &ModelParams) -> usize {
        self.building_height_m
            .iter()
            .filter(|&&h| is_obstacle(h, params))
            .count()
    }
}

#[inline]
fn is_obstacle(height_m: f32, params: &ModelParams) -> bool {
    height_m > 0.0 && height_m as f64 + params.obstacle_clearance_m > params.altitude_m
}

/// A grid that covers a WGS84 box: origin at its south-west corner, ENU extent rounded up to
/// whole cells.
pub fn shape_for_bounds(b: &LatLonBox, cell_size_m: f64) -> (GeoRef, GridShape) {
    let geo = GeoRef::new(b.min_lat, b.min_lon);
    let corners = [
        LatLon {
            lat_deg: b.min_lat,
            lon_deg: b.max_lon,
        },
        LatLon {
            lat_deg: b.max_lat,
            lon_deg: b.max_lon,
        },
        LatLon {
            lat_deg: b.max_lat,
            lon_deg: b.min_lon,
        },
    ];
    let (mut w, mut h) = (0.0f64, 0.0f64);
    for c in corners {
        let p = geo.to_local(c);
        w = w.max(p.x_m);
        h = h.max(p.y_m);
    }
    let cols = (w / cell_size_m).ceil().max(1.0) as u32;
    let rows = (h / cell_size_m).ceil().max(1.0) as u32;
    (geo, GridShape::new(cols, rows, cell_size_m))
}

/// WGS84 rings to a world-frame polygon.
pub fn local_polygon(geo: &GeoRef, outer: &[LatLon], holes: &[Vec<LatLon>]) -> Polygon {
    Polygon {
        outer: outer.iter().map(|p| geo.to_local(*p)).collect(),
        holes: holes
            .iter()
            .map(|h| h.iter().map(|p| geo.to_local(*p)).collect())
            .collect(),
    }
}

/// How OSM features become layers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OsmOptions {
    /// Height of a building without `height` or `building:levels` (m).
    pub default_building_height_m: f64,
    /// Storey height for `building:levels` (m).
    pub level_height_m: f64,
}

impl OsmOptions {
    /// Checks the options; errors name `source` (where the options were given) and the field.
    pub fn validate(&self, source: &str) -> Result<(), InputError> {
        for (field, v) in [
            (
                "osm.default_building_height_m",
                self.default_building_height_m,
            ),
            ("osm.level_height_m", self.level_height_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(InputError::field(
                    source,
                    field,
                    format!("must be a positive number of metres, got {v}"),
                ));
            }
        }
        Ok(())
    }
}

impl Default for OsmOptions {
    fn default() -> Self {
        Self {
            default_building_height_m: 10.0,
            level_height_m: 3.0,
        }
    }
}

/// What painting an OSM extract did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct OsmReport {
    pub buildings: usize,
    pub building_cells: usize,
    pub buildings_outside: usize,
    pub areas: usize,
    pub roads: usize,
    pub warnings: Vec<String>,
}

/// Land use of an OSM building from its `building` value.
pub fn building_land_use(v: &str) -> LandUse {
    match v {
        "industrial" | "warehouse" | "factory" | "manufacture" | "hangar" | "storage_tank" => {
            LandUse::Industrial
        }
        "retail" | "supermarket" | "kiosk" | "shop" | "mall" => LandUse::Retail,
        "commercial" | "office" | "government" | "civic" | "public" | "hospital" | "school"
        | "university" | "college" | "train_station" | "transportation" | "church"
        | "cathedral" | "chapel" | "mosque" | "temple" | "synagogue" | "hotel" | "sports_hall"
        | "stadium" => LandUse::Commercial,
        _ => LandUse::Residential,
    }
}

/// Land use of an OSM ground area, or `None` when its tags mean nothing for the model.
pub fn area_land_use(tags: &BTreeMap<String, String>) -> Option<LandUse> {
    let t = |k: &str| tags.get(k).map(String::as_str);
    if matches!(t("natural"), Some("water" | "wetland"))
        || matches!(t("landuse"), Some("reservoir" | "basin"))
    {
        return Some(LandUse::Water);
    }
    if matches!(t("natural"), Some("wood" | "scrub"))
        || matches!(t("landuse"), Some("forest" | "orchard"))
    {
        return Some(LandUse::Forest);
    }
    if matches!(
        t("leisure"),
        Some("park" | "garden" | "playground" | "pitch" | "dog_park")
    ) || matches!(
        t("landuse"),
        Some("recreation_ground" | "cemetery" | "village_green")
    ) {
        return Some(LandUse::Park);
    }
    if t("area:highway").is_some()
        || matches!(t("highway"), Some("pedestrian"))
        || matches!(t("place"), Some("square"))
    {
        return Some(LandUse::Plaza);
    }
    if matches!(t("amenity"), Some("parking")) {
        return Some(LandUse::Yard);
    }
    match t("landuse") {
        Some(
            "residential" | "commercial" | "retail" | "industrial" | "garages" | "railway"
            | "construction",
        ) => Some(LandUse::Yard),
        Some(
            "grass" | "meadow" | "farmland" | "farmyard" | "greenfield" | "brownfield"
            | "allotments",
        ) => Some(LandUse::Open),
        _ => t("natural").map(|_| LandUse::Open),
    }
}

/// Paved width of a road class (m), `None` for ways that are not ground traffic.
pub fn road_width_m(highway: &str) -> Option<f64> {
    match highway {
        "motorway" | "trunk" | "primary" | "motorway_link" | "trunk_link" | "primary_link" => {
            Some(14.0)
        }
        "secondary" | "tertiary" | "secondary_link" | "tertiary_link" => Some(10.0),
        "residential" | "unclassified" | "living_street" | "service" | "road"
        | "turning_circle" => Some(6.0),
        "pedestrian" | "footway" | "path" | "cycleway" | "steps" | "track" | "bridleway" => {
            Some(3.0)
        }
        _ => None,
    }
}

/// Building height from OSM tags.
pub fn building_height_m(tags: &BTreeMap<String, String>, opts: &OsmOptions) -> f64 {
    if let Some(h) = tags.get("height").and_then(|v| parse_length_m(v)) {
        return h;
    }
    if let Some(l) = tags
        .get("building:levels")
        .and_then(|v| v.trim().parse::<f64>().ok())
        .filter(|l| l.is_finite() && *l >= 0.0)
    {
        let roof = tags
            .get("roof:levels")
            .and_then(|v| v.trim().parse::<f64>().ok())
            .filter(|l| l.is_finite() && *l >= 0.0)
            .unwrap_or(0.0);
        return (l + roof).max(1.0) * opts.level_height_m;
    }
    opts.default_building_height_m
}

/// Paints an OSM extract: ground areas (largest first, so smaller ones stay on top), then
/// roads, then buildings (land use + tallest height per cell).
pub fn paint_osm(
    layers: &mut Layers,
    osm: &OsmData,
    opts: &OsmOptions,
    source: &str,
) -> Result<OsmReport, InputError> {
    opts.validate(source)?;
    let geo = layers.need_geo(source)?;
    let shape = layers.shape;
    let mut rep = OsmReport {
        warnings: osm.warnings.clone(),
        ..OsmReport::default()
    };
    let mut areas: Vec<(f64, LandUse, Polygon)> = Vec::new();
    for a in &osm.areas {
        let Some(lu) = area_land_use(&a.tags) else {
            continue;
        };
        for (k, outer) in a.outer.iter().enumerate() {
            // Holes are attached to the first outer ring (enough for extracts' multipolygons).
            let holes = if k == 0 { a.holes.clone() } else { Vec::new() };
            let poly = local_polygon(&geo, outer, &holes);
            areas.push((poly.area_m2(), lu, poly));
        }
    }
    areas.sort_by(|a, b| b.0.total_cmp(&a.0));
    for (_, lu, poly) in &areas {
        if fill_polygon(shape, poly, |i| layers.land_use[i] = *lu) != Fill::Outside {
            rep.areas += 1;
        }
    }
    for r in &osm.roads {
        let Some(w) = road_width_m(&r.highway) else {
            continue;
        };
        let pts: Vec<Point> = r.nodes.iter().map(|p| geo.to_local(*p)).collect();
        let mut any = false;
        for seg in pts.windows(2) {
            let q = Polygon::segment_buffer(seg[0], seg[1], w);
            any |=
                fill_polygon(shape, &q, |i| layers.land_use[i] = LandUse::Street) != Fill::Outside;
        }
        for p in &pts {
            // Round joints so that bends leave no gaps.
            let c = Polygon::circle(*p, w / 2.0, 12);
            fill_polygon(shape, &c, |i| layers.land_use[i] = LandUse::Street);
        }
        if any {
            rep.roads += 1;
        }
    }
    for b in &osm.buildings {
        let lu = building_land_use(b.tag("building").unwrap_or("yes"));
        let h = building_height_m(&b.tags, opts) as f32;
        let mut painted = false;
        for (k, outer) in b.outer.iter().enumerate() {
            let holes = if k == 0 { b.holes.clone() } else { Vec::new() };
            let poly = local_polygon(&geo, outer, &holes);
            let f = fill_polygon(shape, &poly, |i| {
                layers.land_use[i] = lu;
                if h > layers.building_height_m[i] {
                    layers.building_height_m[i] = h;
                }
            });
            if let Fill::Covered { cells, .. } = f {
                painted = true;
                rep.building_cells += cells;
            }
        }
        if painted {
            rep.buildings += 1;
        } else {
            rep.buildings_outside += 1;
            rep.warnings
                .push(format!("{source}: building {} lies outside the map", b.id));
        }
    }
    Ok(rep)
}

/// What painting geozones did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ZoneReport {
    /// Zones painted (restricting, applying at the altitude, at least partly on the map).
    pub painted: Vec<String>,
    /// Zones skipped: not restricting, authorised, or outside the vertical limits.
    pub skipped: Vec<String>,
    /// Zones that apply but lie entirely outside the map.
    pub outside: Vec<String>,
    pub cells: usize,
}

/// Marks the cells of every zone that restricts flight at `altitude_m` as no-fly.
/// `authorised` lists zone ids the operator holds an authorisation for. It is an error when
/// the file has applicable zones and every one of them lies outside the map (wrong file or
/// wrong area); single zones outside are listed in the report.
pub fn paint_zones(
    layers: &mut Layers,
    zones: &[GeoZone],
    altitude_m: f64,
    ground_amsl_m: f64,
    authorised: &[String],
    source: &str,
) -> Result<ZoneReport, InputError> {
    let geo = layers.need_geo(source)?;
    let shape = layers.shape;
    let mut rep = ZoneReport::default();
    for z in zones {
        if !z.restricts() || authorised.contains(&z.id) || !z.applies_at(altitude_m, ground_amsl_m)
        {
            rep.skipped.push(z.id.clone());
            continue;
        }
        let mut inside = false;
        for s in &z.shapes {
            let poly = match s {
                ZoneShape::Polygon(rings) => local_polygon(&geo, &rings[0], &rings[1..]),
                ZoneShape::Circle { center, radius_m } => {
                    Polygon::circle(geo.to_local(*center), *radius_m, 72)
                }
            };
            if let Fill::Covered { cells, .. } =
                fill_polygon(shape, &poly, |i| layers.no_fly[i] = true)
            {
                inside = true;
                rep.cells += cells;
            }
        }
        if inside {
            rep.painted.push(z.id.clone());
        } else {
            rep.outside.push(z.id.clone());
        }
    }
    if rep.painted.is_empty() && !rep.outside.is_empty() {
        return Err(InputError::OutsideMap {
            source_name: source.to_string(),
            what: format!("every applicable zone ({})", rep.outside.join(", ")),
            detail: format!(
                "map of {:.0} m x {:.0} m from {}",
                shape.width_m(),
                shape.height_m(),
                layers.geo.map_or("(no geo)".into(), |g| format!(
                    "{:.6}, {:.6}",
                    g.lat_deg, g.lon_deg
                ))
            ),
        });
    }
    Ok(rep)
}

/// Overwrites density with a raster where it has data; returns the number of cells set.
/// A raster that covers no cell of the map is an error.
pub fn apply_density_raster(
    layers: &mut Layers,
    raster: &DensityRaster,
    crs: RasterCrs,
    source: &str,
) -> Result<usize, InputError> {
    let geo = match crs {
        RasterCrs::Wgs84 => Some(layers.need_geo(source)?),
        RasterCrs::Local => None,
    };
    let mut set = 0;
    for i in 0..layers.len() {
        let c = layers.shape.center_of(i);
        let (x, y) = match &geo {
            Some(g) => {
                let ll = g.to_wgs84(c);
                (ll.lon_deg, ll.lat_deg)
            }
            None => (c.x_m, c.y_m),
        };
        if let Some(v) = raster.sample(x, y) {
            layers.density[i] = v as f32;
            set += 1;
        }
    }
    if set == 0 {
        let (w, s, e, n) = raster.bounds();
        return Err(InputError::OutsideMap {
            source_name: source.to_string(),
            what: "the population grid".into(),
            detail: format!("grid bounds x {w}..{e}, y {s}..{n}, or no data over the map"),
        });
    }
    Ok(set)
}

/// Paints census-table densities onto their areas' polygons (`(code, rings)`, WGS84).
/// Returns the number of cells set; areas whose code is not in the table are listed.
pub fn apply_table_polygons(
    layers: &mut Layers,
    table: &PopulationTable,
    areas: &[super::population::CensusArea],
    source: &str,
) -> Result<(usize, Vec<String>), InputError> {
    let geo = layers.need_geo(source)?;
    let shape = layers.shape;
    let mut set = 0;
    let mut unknown = Vec::new();
    let mut any_inside = false;
    for (code, rings) in areas {
        let Some(&d) = table.density_per_m2.get(code) else {
            unknown.push(code.clone());
            continue;
        };
        let poly = local_polygon(&geo, &rings[0], &rings[1..]);
        if let Fill::Covered { cells, .. } =
            fill_polygon(shape, &poly, |i| layers.density[i] = d as f32)
        {
            any_inside = true;
            set += cells;
        }
    }
    if !areas.is_empty() && !any_inside && unknown.len() < areas.len() {
        return Err(InputError::OutsideMap {
            source_name: source.to_string(),
            what: "every census area".into(),
            detail: format!("{} areas", areas.len()),
        });
    }
    Ok((set, unknown))
}

/// A named place of a world (for scenarios and demos).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Landmark {
    pub name: String,
    pub x_m: f64,
    pub y_m: f64,
}

/// Everything needed to compute a risk-map: layers, aircraft, model parameters, and the
/// population's time of day.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    pub layers: Layers,
    pub profile: UavProfile,
    pub params: ModelParams,
    pub land_use_table: LandUseTable,
    pub time_profile: TimeProfile,
    /// Local hour of day (0..24) for the time-of-day factors.
    pub hour: f64,
    pub landmarks: Vec<Landmark>,
}

/// Per-map constants of the risk computation.
#[derive(Debug, Clone)]
pub(crate) struct RiskContext {
    model: CasualtyModel,
    factors: [f64; 4],
    crowd_pf: f64,
}

impl World {
    pub fn new(layers: Layers, profile: UavProfile, params: ModelParams) -> Self {
        Self {
            layers,
            profile,
            params,
            land_use_table: LandUseTable::default(),
            time_profile: TimeProfile::flat(),
            hour: 12.0,
            landmarks: Vec::new(),
        }
    }

    pub fn shape(&self) -> GridShape {
        self.layers.shape
    }

    /// The casualty model of this world's aircraft at its altitude.
    pub fn casualty_model(&self) -> CasualtyModel {
        CasualtyModel::new(&self.profile, &self.params)
    }

    pub(crate) fn context(&self) -> RiskContext {
        let model = self.casualty_model();
        let crowd_pf = model.fatality(self.land_use_table.get(LandUse::Plaza).sheltering);
        RiskContext {
            factors: self.time_profile.factors_at(self.hour),
            model,
            crowd_pf,
        }
    }

    /// Risk-cost of cell `i` with `crowd` extra outdoor people per m^2 and an optional forced
    /// no-fly flag (dynamic events).
    #[inline]
    pub(crate) fn cell_risk(
        &self,
        ctx: &RiskContext,
        i: usize,
        crowd: f64,
        forced_no_fly: bool,
    ) -> f32 {
        let l = &self.layers;
        if forced_no_fly || l.no_fly[i] || is_obstacle(l.building_height_m[i], &self.params) {
            return 1.0;
        }
        let lu = l.land_use[i];
        let rho = l.density[i] as f64 * ctx.factors[lu.pop_group() as usize];
        let m = &ctx.model;
        let mut exposure = 0.0;
        if rho > 0.0 {
            exposure += rho * m.fatality(l.sheltering[i] as f64);
        }
        if crowd > 0.0 {
            exposure += crowd * ctx.crowd_pf;
        }
        let p = m.crash_rate_per_h * m.exposed_area_m2 * exposure;
        m.risk_cost(p) as f32
    }

    /// Casualty rate (fatalities per flight hour) of cell `i` without events; `None` on
    /// obstacle and no-fly cells.
    pub fn casualty_rate(&self, i: usize) -> Option<f64> {
        let l = &self.layers;
        if l.no_fly[i] || is_obstacle(l.building_height_m[i], &self.params) {
            return None;
        }
        let ctx = self.context();
        let rho = l.density[i] as f64 * ctx.factors[l.land_use[i].pop_group() as usize];
        Some(ctx.model.casualty_rate(rho, l.sheltering[i] as f64))
    }

    /// The risk-map (paper Eq. 1) of this world.
    pub fn risk_grid(&self) -> RiskGrid {
        let ctx = self.context();
        let values: Vec<f32> = (0..self.layers.len())
            .map(|i| self.cell_risk(&ctx, i, 0.0, false))
            .collect();
        let s = self.layers.shape;
        RiskGrid::new(s.width, s.height, s.cell_size_m, self.params.r_min, values)
            .expect("risk-costs are in [r_min, 1] and the shape was validated")
            .with_geo(self.layers.geo)
    }

    /// Checks the parts (shape, profile, parameters) before a map is computed.
    pub fn validate(&self, source: &str) -> Result<(), InputError> {
        let s = self.layers.shape;
        if s.width == 0 || s.height == 0 || !(s.cell_size_m.is_finite() && s.cell_size_m > 0.0) {
            return Err(InputError::field(
                source,
                "grid",
                format!(
                    "impossible grid {} x {} cells of {} m",
                    s.width, s.height, s.cell_size_m
                ),
            ));
        }
        if (s.width as u64) * (s.height as u64) > (1u64 << 31) {
            return Err(InputError::field(source, "grid", "more than 2^31 cells"));
        }
        if !(MIN_CELL_SIZE_M..=MAX_CELL_SIZE_M).contains(&s.cell_size_m) {
            return Err(InputError::field(
                source,
                "cell_size_m",
                format!(
                    "{:e} m is outside the supported range [{MIN_CELL_SIZE_M} m, {MAX_CELL_SIZE_M} m]",
                    s.cell_size_m
                ),
            ));
        }
        self.profile.validate(source)?;
        self.params.validate(source)?;
        if !(self.hour.is_finite() && (0.0..24.0).contains(&self.hour)) {
            return Err(InputError::field(
                source,
                "hour",
                format!("must be in [0, 24), got {}", self.hour),
            ));
        }
        Ok(())
    }

    /// The landmark called `name`.
    pub fn landmark(&self, name: &str) -> Option<&Landmark> {
        self.landmarks.iter().find(|l| l.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_world() -> World {
        let shape = GridShape::new(4, 2, 5.0);
        let mut l = Layers::new(shape, None);
        l.land_use = vec![
            LandUse::Street,
            LandUse::Residential,
            LandUse::Park,
            LandUse::Plaza,
            LandUse::Street,
            LandUse::Street,
            LandUse::Residential,
            LandUse::Water,
        ];
        l.building_height_m[6] = 80.0;
        l.derive_from_land_use(&LandUseTable::default());
        l.no_fly[5] = true;
        World::new(l, UavProfile::builtin_default(), ModelParams::default())
    }

    #[test]
    fn combination_matches_the_formula() {
        let w = small_world();
        let g = w.risk_grid();
        let m = w.casualty_model();
        // Street: 0.02 people/m2, p_s 2.5 -> the docs' worked example, 0.072345.
        assert!(
            (g.values()[0] as f64 - 0.072345).abs() < 2e-6,
            "{}",
            g.values()[0]
        );
        // Residential building: 0.03 people/m2 at p_s 5.
        let want = (1e-6 * 0.03 * m.exposed_area_m2 * m.fatality(5.0) / 1e-6).max(0.01);
        assert!((g.values()[1] as f64 - want).abs() < 1e-6);
        // Plaza: 0.05 people/m2 in the open -> P_f ~ 1 -> 0.38.
        assert!((g.values()[3] as f64 - 0.05 * m.exposed_area_m2).abs() < 1e-4);
        // No-fly and obstacle (80 m building above 60 m) are 1; water is r_min.
        assert_eq!(g.values()[5], 1.0);
        assert_eq!(g.values()[6], 1.0);
        assert_eq!(g.values()[7], 0.01);
        // Flying higher than the building clears the obstacle.
        let mut w2 = w.clone();
        w2.params.altitude_m = 90.0;
        assert!(w2.risk_grid().values()[6] < 1.0);
        assert_eq!(w.casualty_rate(6), None);
        assert!((w.casualty_rate(0).unwrap() - 7.2345e-8).abs() < 2e-12);
    }

    #[test]
    fn time_of_day_scales_by_group() {
        let mut w = small_world();
        w.time_profile = TimeProfile::nhaps_default();
        w.hour = 3.0;
        let night = w.risk_grid();
        w.hour = 12.0;
        let noon = w.risk_grid();
        // Streets (outdoor) busier at noon; homes fuller at night.
        assert!(noon.values()[0] > night.values()[0]);
        assert!(noon.values()[1] < night.values()[1] || night.values()[1] == 0.01);
    }

    #[test]
    fn overrides_and_validation() {
        let mut t = LandUseTable::default();
        let mut o = BTreeMap::new();
        o.insert(
            "street".to_string(),
            LandUseOverride {
                sheltering: Some(2.0),
                density_per_m2: None,
            },
        );
        t.apply_overrides(&o, "c.toml").unwrap();
        assert_eq!(t.get(LandUse::Street).sheltering, 2.0);
        assert_eq!(t.get(LandUse::Street).density_per_m2, 0.02);
        o.insert("lava".to_string(), LandUseOverride::default());
        let e = t.apply_overrides(&o, "c.toml").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("c.toml: field `land_use.lava`: unknown land use"),
            "{e}"
        );
        let mut w = small_world();
        w.profile.mass_kg = -1.0;
        assert!(
            w.validate("c.toml")
                .unwrap_err()
                .to_string()
                .contains("mass_kg")
        );
        // A cell size the risk grid refuses is refused here, before the map is computed.
        let mut w = small_world();
        w.layers.shape.cell_size_m = 1e6;
        assert_eq!(
            w.validate("c.toml").unwrap_err().to_string(),
            "c.toml: field `cell_size_m`: 1e6 m is outside the supported range [0.001 m, 100000 m]"
        );
    }

    #[test]
    fn osm_tag_mapping() {
        assert_eq!(building_land_use("warehouse"), LandUse::Industrial);
        assert_eq!(building_land_use("house"), LandUse::Residential);
        assert_eq!(building_land_use("office"), LandUse::Commercial);
        let mut tags = BTreeMap::new();
        tags.insert("building:levels".to_string(), "4".to_string());
        assert_eq!(building_height_m(&tags, &OsmOptions::default()), 12.0);
        tags.insert("height".to_string(), "31 m".to_string());
        assert_eq!(building_height_m(&tags, &OsmOptions::default()), 31.0);
        assert_eq!(
            building_height_m(&BTreeMap::new(), &OsmOptions::default()),
            10.0
        );
        let mut a = BTreeMap::new();
        a.insert("leisure".to_string(), "park".to_string());
        assert_eq!(area_land_use(&a), Some(LandUse::Park));
    }
}
