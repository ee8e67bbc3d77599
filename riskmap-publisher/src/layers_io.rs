//! The I/O shell around `common::riskmodel`: reads the build config and the layer files,
//! assembles a [`World`], and reads/writes map files by extension.
//!
//! Build config (TOML, every key optional; paths are relative to the config file):
//!
//! ```toml
//! cell_size_m = 5.0            # --cell-size-m overrides
//! hour = 12.0                  # local hour for the time-of-day population factors
//! ground_amsl_m = 0.0          # ground elevation, for AMSL geozone limits
//! profile = "data/aircraft/seedpod-default.toml"   # or an inline [profile] table
//!
//! [model]                      # common::riskmodel::ModelParams; --altitude-m overrides
//! altitude_m = 60.0
//! max_acceptable_risk_per_h = 1e-6
//!
//! [grid]                       # explicit extent (else the OSM bounds, else the built-in city)
//! origin_lat = 48.135
//! origin_lon = 10.068
//! width_m = 220.0
//! height_m = 220.0
//!
//! [osm]
//! file = "town.osm"
//! default_building_height_m = 10.0
//! level_height_m = 3.0
//!
//! [geozones]
//! files = ["zones.json"]
//! authorised = ["LSXX"]        # zone ids we hold an authorisation for
//!
//! [population]
//! file = "density.asc"         # .asc or .tif
//! unit = "people_per_km2"      # people_per_m2 | people_per_ha | people_per_km2 (required)
//! crs = "wgs84"                # wgs84 (lon/lat degrees) | local (the map's metres)
//! table = "wards.csv"          # a census table mapped onto polygons...
//! table_unit = "people_per_ha"
//! areas = "wards.geojson"      # ...whose features carry the code
//! code_column = "code"
//! density_column = "density"
//! code_property = "code"
//!
//! [land_use.street]            # sheltering and default density per land use
//! sheltering = 2.5
//! density_per_m2 = 0.02
//!
//! [city]                       # the built-in city, when no --osm and no [grid]
//! seed = 1
//! width_m = 2000.0
//! height_m = 1500.0
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use common::formats::{LoadOptions, asc, nav2, rpm};
use common::geo::GeoRef;
use common::grid::{MAX_CELL_SIZE_M, MIN_CELL_SIZE_M, RiskGrid};
use common::riskmodel::layers::{
    LandUseOverride, LandUseTable, OsmOptions, apply_density_raster, apply_table_polygons,
    paint_osm, paint_zones, shape_for_bounds,
};
use common::riskmodel::population::{
    DensityRaster, DensityUnit, PopulationTable, RasterCrs, TimeProfile, parse_area_polygons,
};
use common::riskmodel::{
    CityParams, GridShape, Layers, MAX_BUILD_CELLS, ModelParams, UavProfile, World, city, geozones,
    osm,
};
use serde::Deserialize;

/// `profile = "file.toml"` or an inline table.
#[derive(Debug, Clone)]
pub enum ProfileRef {
    Path(PathBuf),
    Inline(UavProfile),
}

impl<'de> Deserialize<'de> for ProfileRef {
    /// Chosen by the value's type, a string or a table, so that a misspelled key of an inline
    /// table is reported as that key (an untagged enum only says that no variant matched).
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Either;
        impl<'de> serde::de::Visitor<'de> for Either {
            type Value = ProfileRef;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a profile file name or an inline profile table")
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<ProfileRef, E> {
                Ok(ProfileRef::Path(PathBuf::from(s)))
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, m: A) -> Result<ProfileRef, A::Error> {
                UavProfile::deserialize(serde::de::value::MapAccessDeserializer::new(m))
                    .map(ProfileRef::Inline)
            }
        }
        d.deserialize_any(Either)
    }
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSection {
    pub origin_lat: f64,
    pub origin_lon: f64,
    pub width_m: f64,
    pub height_m: f64,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OsmSection {
    pub file: Option<PathBuf>,
    pub default_building_height_m: Option<f64>,
    pub level_height_m: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeozoneSection {
    #[serde(default)]
    pub files: Vec<PathBuf>,
    #[serde(default)]
    pub authorised: Vec<String>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PopulationSection {
    pub file: Option<PathBuf>,
    pub unit: Option<String>,
    pub crs: Option<String>,
    pub table: Option<PathBuf>,
    pub table_unit: Option<String>,
    pub areas: Option<PathBuf>,
    pub code_column: Option<String>,
    pub density_column: Option<String>,
    pub code_property: Option<String>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CitySection {
    pub seed: Option<u64>,
    pub width_m: Option<f64>,
    pub height_m: Option<f64>,
}

/// The build config file.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BuildConfig {
    pub cell_size_m: Option<f64>,
    pub hour: Option<f64>,
    pub ground_amsl_m: Option<f64>,
    pub profile: Option<ProfileRef>,
    pub model: Option<ModelParams>,
    pub grid: Option<GridSection>,
    #[serde(default)]
    pub osm: OsmSection,
    #[serde(default)]
    pub geozones: GeozoneSection,
    #[serde(default)]
    pub population: PopulationSection,
    #[serde(default)]
    pub land_use: BTreeMap<String, LandUseOverride>,
    #[serde(default)]
    pub city: CitySection,
}

/// Everything `build` needs, after the CLI has overridden the config.
#[derive(Debug, Clone, Default)]
pub struct BuildInputs {
    pub config: BuildConfig,
    /// Directory config paths are relative to.
    pub base_dir: PathBuf,
    /// Name of the config file for messages.
    pub config_name: String,
    pub osm: Option<PathBuf>,
    pub geozones: Vec<PathBuf>,
    pub population: Option<PathBuf>,
    pub population_unit: Option<String>,
    pub cell_size_m: Option<f64>,
    pub altitude_m: Option<f64>,
    pub profile: Option<PathBuf>,
}

/// What the build did (printed as JSON by the CLI).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct BuildReport {
    pub base: String,
    pub buildings: usize,
    pub building_cells: usize,
    pub zones_painted: Vec<String>,
    pub zones_skipped: Vec<String>,
    pub zones_outside: Vec<String>,
    pub population_cells: usize,
    pub warnings: Vec<String>,
}

fn read_text(path: &Path) -> anyhow::Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))
}

fn read_bytes(path: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))
}

impl BuildConfig {
    /// Parses a config; errors name the file, line and key.
    pub fn from_toml_str(text: &str, source: &str) -> anyhow::Result<Self> {
        toml::from_str(text).map_err(|e| {
            let (line, col) = e
                .span()
                .map(|s| {
                    let before = &text[..s.start.min(text.len())];
                    (
                        before.matches('\n').count() + 1,
                        s.start - before.rfind('\n').map_or(0, |p| p + 1) + 1,
                    )
                })
                .unwrap_or((0, 0));
            anyhow::anyhow!("{source}: line {line}, column {col}: {}", e.message())
        })
    }
}

impl BuildInputs {
    /// Loads `--config FILE` (if any) into a fresh set of inputs.
    pub fn with_config(path: Option<&Path>) -> anyhow::Result<Self> {
        let mut inp = BuildInputs::default();
        if let Some(p) = path {
            let text = read_text(p)?;
            inp.config_name = p.display().to_string();
            inp.config = BuildConfig::from_toml_str(&text, &inp.config_name)?;
            inp.base_dir = p.parent().map(Path::to_path_buf).unwrap_or_default();
        } else {
            inp.config_name = "(command line)".into();
        }
        Ok(inp)
    }

    fn rel(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }

    fn profile(&self) -> anyhow::Result<UavProfile> {
        if let Some(p) = &self.profile {
            return load_profile(p);
        }
        match &self.config.profile {
            Some(ProfileRef::Path(p)) => load_profile(&self.rel(p)),
            Some(ProfileRef::Inline(p)) => {
                p.validate(&format!("{}: [profile]", self.config_name))?;
                Ok(p.clone())
            }
            None => Ok(UavProfile::builtin_default()),
        }
    }

    fn params(&self) -> anyhow::Result<ModelParams> {
        let mut m = self.config.model.clone().unwrap_or_default();
        if let Some(a) = self.altitude_m {
            m.altitude_m = a;
        }
        let src = if self.altitude_m.is_some() {
            "--altitude-m / [model]".to_string()
        } else {
            format!("{}: [model]", self.config_name)
        };
        m.validate(&src)?;
        Ok(m)
    }

    fn cell_size(&self) -> anyhow::Result<f64> {
        let cs = self.cell_size_m.or(self.config.cell_size_m).unwrap_or(5.0);
        if !(cs.is_finite() && cs > 0.0) {
            bail!("--cell-size-m / cell_size_m: must be a positive number of metres, got {cs}");
        }
        if !(MIN_CELL_SIZE_M..=MAX_CELL_SIZE_M).contains(&cs) {
            bail!(
                "--cell-size-m / cell_size_m: {cs:e} m is outside the supported range \
                 [{MIN_CELL_SIZE_M} m, {MAX_CELL_SIZE_M} m]"
            );
        }
        Ok(cs)
    }
}

/// Longest side of a built map (see [`build_world`]).
const MAX_BUILD_EXTENT_M: f64 = 1.0e6;

/// The size limits of a map to build, checked before its layers are allocated.
fn check_build_size(shape: &GridShape) -> anyhow::Result<()> {
    let cells = shape.width as u64 * shape.height as u64;
    let (w_m, h_m) = (
        shape.width as f64 * shape.cell_size_m,
        shape.height as f64 * shape.cell_size_m,
    );
    if w_m.max(h_m) > MAX_BUILD_EXTENT_M {
        bail!(
            "the map of {:.0} x {:.0} km is too large: at most {:.0} km a side fit one local plane",
            w_m / 1e3,
            h_m / 1e3,
            MAX_BUILD_EXTENT_M / 1e3
        );
    }
    if cells > MAX_BUILD_CELLS {
        bail!(
            "the map of {} x {} cells of {} m ({cells} cells, about {:.1} GB to build) is too \
             large: at most {MAX_BUILD_CELLS} cells; use a larger --cell-size-m",
            shape.width,
            shape.height,
            shape.cell_size_m,
            cells as f64 * 22.0 / 1e9
        );
    }
    Ok(())
}

/// Reads and validates a UAV profile file.
pub fn load_profile(path: &Path) -> anyhow::Result<UavProfile> {
    let text = read_text(path)?;
    Ok(UavProfile::from_toml_str(
        &text,
        &path.display().to_string(),
    )?)
}

/// Builds the world the inputs describe.
pub fn build_world(inp: &BuildInputs) -> anyhow::Result<(World, BuildReport)> {
    let cfg = &inp.config;
    let profile = inp.profile()?;
    let params = inp.params()?;
    let cs = inp.cell_size()?;
    let hour = cfg.hour.unwrap_or(12.0);
    if !(hour.is_finite() && (0.0..24.0).contains(&hour)) {
        bail!(
            "{}: field `hour`: must be in [0, 24), got {hour}",
            inp.config_name
        );
    }
    let mut table = LandUseTable::default();
    table.apply_overrides(&cfg.land_use, &inp.config_name)?;
    let mut report = BuildReport::default();

    let osm_path = inp
        .osm
        .clone()
        .or_else(|| cfg.osm.file.as_ref().map(|p| inp.rel(p)));
    let osm_data = match &osm_path {
        Some(p) => {
            let name = p.display().to_string();
            Some((osm::parse_osm(&read_text(p)?, &name)?, name))
        }
        None => None,
    };

    let mut world = if cfg.grid.is_none() && osm_data.is_none() {
        // The built-in city.
        let d = CityParams::default();
        let c = &cfg.city;
        let p = CityParams {
            width_m: c.width_m.unwrap_or(d.width_m),
            height_m: c.height_m.unwrap_or(d.height_m),
            cell_size_m: cs,
            seed: c.seed.unwrap_or(d.seed),
            hour,
            geo: d.geo,
            profile: profile.clone(),
            params: params.clone(),
        };
        report.base = format!("built-in city (seed {})", p.seed);
        if p.width_m.is_finite() && p.height_m.is_finite() && p.width_m > 0.0 && p.height_m > 0.0 {
            check_build_size(&GridShape::new(
                (p.width_m / cs).ceil().min(u32::MAX as f64) as u32,
                (p.height_m / cs).ceil().min(u32::MAX as f64) as u32,
                cs,
            ))?;
        }
        let mut w = city::try_builtin_city(&p)?;
        if !cfg.land_use.is_empty() {
            w.layers.derive_from_land_use(&table);
            w.land_use_table = table.clone();
        }
        w
    } else {
        let (geo, shape) = match (&cfg.grid, &osm_data) {
            (Some(g), _) => {
                let src = &inp.config_name;
                for (f, v) in [("grid.width_m", g.width_m), ("grid.height_m", g.height_m)] {
                    if !(v.is_finite() && v > 0.0) {
                        bail!("{src}: field `{f}`: must be a positive number of metres, got {v}");
                    }
                }
                if !((-90.0..=90.0).contains(&g.origin_lat)
                    && (-180.0..=180.0).contains(&g.origin_lon))
                {
                    bail!("{src}: field `grid.origin_lat`/`origin_lon`: not a WGS84 position");
                }
                let cols = (g.width_m / cs).ceil().max(1.0) as u32;
                let rows = (g.height_m / cs).ceil().max(1.0) as u32;
                (
                    GeoRef::new(g.origin_lat, g.origin_lon),
                    GridShape::new(cols, rows, cs),
                )
            }
            (None, Some((d, name))) => {
                let b = d.extent().with_context(|| {
                    format!("{name}: no <bounds> and no features: the map extent is unknown")
                })?;
                // The map is a plane tangent at its south-west corner: it stands for the
                // ground over a region, not over a continent, where the box's corners would
                // wrap around and give a map of one column.
                let mid = (0.5 * (b.min_lat + b.max_lat)).to_radians().cos();
                let span_m =
                    111_320.0 * (b.max_lat - b.min_lat).max((b.max_lon - b.min_lon) * mid.max(0.0));
                if span_m > MAX_BUILD_EXTENT_M {
                    bail!(
                        "{name}: the map extent ({:.4}..{:.4} N, {:.4}..{:.4} E) spans about {:.0} km; \
                         at most {:.0} km fit one local plane",
                        b.min_lat,
                        b.max_lat,
                        b.min_lon,
                        b.max_lon,
                        span_m / 1e3,
                        MAX_BUILD_EXTENT_M / 1e3
                    );
                }
                shape_for_bounds(&b, cs)
            }
            (None, None) => unreachable!("handled above"),
        };
        check_build_size(&shape)?;
        report.base = format!(
            "{} x {} cells of {cs} m at {:.6}, {:.6}",
            shape.width, shape.height, geo.lat_deg, geo.lon_deg
        );
        let mut layers = Layers::new(shape, Some(geo));
        if let Some((d, name)) = &osm_data {
            let d0 = OsmOptions::default();
            let opts = OsmOptions {
                default_building_height_m: cfg
                    .osm
                    .default_building_height_m
                    .unwrap_or(d0.default_building_height_m),
                level_height_m: cfg.osm.level_height_m.unwrap_or(d0.level_height_m),
            };
            // These come from the config, not from the OSM file: errors name the config.
            opts.validate(&inp.config_name)?;
            let r = paint_osm(&mut layers, d, &opts, name)?;
            report.buildings = r.buildings;
            report.building_cells = r.building_cells;
            report.warnings.extend(r.warnings);
        }
        layers.derive_from_land_use(&table);
        let mut w = World::new(layers, profile.clone(), params.clone());
        w.land_use_table = table.clone();
        w.time_profile = TimeProfile::nhaps_default();
        w.hour = hour;
        w
    };

    // Population.
    let pop = &cfg.population;
    let pop_file = inp
        .population
        .clone()
        .or_else(|| pop.file.as_ref().map(|p| inp.rel(p)));
    if let Some(p) = &pop_file {
        let name = p.display().to_string();
        let unit_s = inp.population_unit.clone().or_else(|| pop.unit.clone()).with_context(|| {
            format!(
                "{name}: the population density unit is not stated: set `unit` in the [population] \
                 section of --config, or --population-unit (people_per_m2, people_per_ha, people_per_km2)"
            )
        })?;
        let unit_src = if inp.population_unit.is_some() {
            "--population-unit".to_string()
        } else {
            inp.config_name.clone()
        };
        let unit = DensityUnit::parse(&unit_s, &unit_src, "population.unit")?;
        let crs = match &pop.crs {
            Some(c) => RasterCrs::parse(c, &inp.config_name, "population.crs")?,
            None => RasterCrs::Wgs84,
        };
        let ext = p
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        let raster = match ext.as_str() {
            "asc" => DensityRaster::from_esri_ascii(&read_text(p)?, &name, unit)?,
            "tif" | "tiff" => DensityRaster::from_geotiff(&read_bytes(p)?, &name, unit)?,
            other => {
                bail!("{name}: unknown population grid format {other:?}: expected .asc or .tif")
            }
        };
        report.population_cells = apply_density_raster(&mut world.layers, &raster, crs, &name)?;
    }
    if let Some(t) = &pop.table {
        let tp = inp.rel(t);
        let tname = tp.display().to_string();
        let unit_s = pop.table_unit.clone().with_context(|| {
            format!(
                "{}: [population] `table_unit` is required with `table`",
                inp.config_name
            )
        })?;
        let unit = DensityUnit::parse(&unit_s, &inp.config_name, "population.table_unit")?;
        let table = PopulationTable::from_csv(
            &read_text(&tp)?,
            &tname,
            pop.code_column.as_deref().unwrap_or("code"),
            pop.density_column.as_deref().unwrap_or("density"),
            unit,
        )?;
        let ap = pop.areas.as_ref().map(|a| inp.rel(a)).with_context(|| {
            format!(
                "{}: [population] `areas` (GeoJSON polygons) is required with `table`",
                inp.config_name
            )
        })?;
        let aname = ap.display().to_string();
        let areas = parse_area_polygons(
            &read_text(&ap)?,
            &aname,
            pop.code_property.as_deref().unwrap_or("code"),
        )?;
        let (cells, unknown) = apply_table_polygons(&mut world.layers, &table, &areas, &aname)?;
        report.population_cells += cells;
        if !unknown.is_empty() {
            report.warnings.push(format!(
                "{aname}: {} areas have codes not in {tname}: {:?}",
                unknown.len(),
                unknown
            ));
        }
    }

    // No-fly zones.
    let mut zone_files: Vec<PathBuf> = cfg.geozones.files.iter().map(|p| inp.rel(p)).collect();
    zone_files.extend(inp.geozones.iter().cloned());
    let ground = cfg.ground_amsl_m.unwrap_or(0.0);
    if !ground.is_finite() {
        bail!(
            "{}: field `ground_amsl_m`: must be a finite number of metres, got {ground}",
            inp.config_name
        );
    }
    for zf in &zone_files {
        let name = zf.display().to_string();
        let zones = geozones::parse_geozones(&read_text(zf)?, &name)?;
        if zones.is_empty() {
            report
                .warnings
                .push(format!("{name}: the file holds no zones"));
        }
        // Authorisations go by id: one id on several zones lifts them all.
        let mut ids: BTreeMap<&str, usize> = BTreeMap::new();
        for z in &zones {
            *ids.entry(z.id.as_str()).or_default() += 1;
        }
        for (id, n) in ids.into_iter().filter(|&(_, n)| n > 1) {
            report.warnings.push(format!(
                "{name}: zone id {id:?} is used by {n} zones: authorising it lifts all of them"
            ));
        }
        let r = paint_zones(
            &mut world.layers,
            &zones,
            params.altitude_m,
            ground,
            &cfg.geozones.authorised,
            &name,
        )?;
        if !r.outside.is_empty() {
            report
                .warnings
                .push(format!("{name}: zones outside the map: {:?}", r.outside));
        }
        report.zones_painted.extend(r.painted);
        report.zones_skipped.extend(r.skipped);
        report.zones_outside.extend(r.outside);
    }
    world.validate(&inp.config_name)?;
    Ok((world, report))
}

/// Map file kinds, by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapFormat {
    Rpm,
    Asc,
    Nav2,
}

impl MapFormat {
    pub fn of_path(p: &Path) -> Self {
        match p
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("asc") => Self::Asc,
            Some("yaml" | "yml") => Self::Nav2,
            _ => Self::Rpm,
        }
    }
}

/// Writes a grid: `.asc` ESRI ASCII, `.yaml` Nav2 YAML + PGM next to it, else `.rpm`.
/// Returns the files written.
pub fn write_map(grid: &RiskGrid, out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let write = |p: &Path, bytes: &[u8]| {
        std::fs::write(p, bytes).with_context(|| format!("{}: cannot write", p.display()))
    };
    match MapFormat::of_path(out) {
        MapFormat::Asc => {
            write(out, asc::write(grid, 0.0, 0.0).as_bytes())?;
            Ok(vec![out.to_path_buf()])
        }
        MapFormat::Nav2 => {
            let pgm = out.with_extension("pgm");
            let name = pgm
                .file_name()
                .and_then(|n| n.to_str())
                .context("output file name is not UTF-8")?;
            let files = nav2::write(grid, name, nav2::WriteMode::Scale);
            write(out, files.yaml.as_bytes())?;
            write(&pgm, &files.pgm)?;
            Ok(vec![out.to_path_buf(), pgm])
        }
        MapFormat::Rpm => {
            write(out, &rpm::write(grid))?;
            Ok(vec![out.to_path_buf()])
        }
    }
}

/// Reads a map written by [`write_map`] (or any `.rpm`, `.asc`, Nav2 `.yaml`).
pub fn read_map(path: &Path) -> anyhow::Result<RiskGrid> {
    let name = path.display().to_string();
    let bytes = read_bytes(path)?;
    let opts = LoadOptions::default();
    Ok(match MapFormat::of_path(path) {
        MapFormat::Rpm => rpm::parse(&bytes, &name, &opts)?,
        MapFormat::Asc => asc::parse(&bytes, &name, &opts)?.grid,
        MapFormat::Nav2 => {
            let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
            nav2::parse(&bytes, &name, &opts, |img| {
                let p = if Path::new(img).is_absolute() {
                    PathBuf::from(img)
                } else {
                    dir.join(img)
                };
                std::fs::read(&p).map_err(|e| format!("{}: {e}", p.display()))
            })?
            .grid
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_errors_name_file_and_key() {
        let e = BuildConfig::from_toml_str("cell_size_m = 5\n[osm]\nfiel = \"x\"\n", "b.toml")
            .unwrap_err();
        let s = e.to_string();
        assert!(s.starts_with("b.toml: line 3"), "{s}");
        assert!(s.contains("fiel"), "{s}");
        let c = BuildConfig::from_toml_str(
            "profile = \"a.toml\"\n[model]\naltitude_m = 30\n[land_use.park]\nsheltering = 2\n",
            "b.toml",
        )
        .unwrap();
        assert!(matches!(c.profile, Some(ProfileRef::Path(_))));
        assert_eq!(c.model.unwrap().altitude_m, 30.0);
        assert_eq!(c.land_use["park"].sheltering, Some(2.0));
        // An inline profile: the misspelled key itself is named.
        let e = BuildConfig::from_toml_str("[profile]\ndrag_coef = 0.3\n", "b.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("drag_coef"), "{e}");
        assert!(!e.contains("untagged"), "{e}");
        let e = BuildConfig::from_toml_str("profile = 3\n", "b.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("a profile file name or an inline profile table"),
            "{e}"
        );
    }

    #[test]
    fn formats_by_extension() {
        assert_eq!(MapFormat::of_path(Path::new("a.asc")), MapFormat::Asc);
        assert_eq!(MapFormat::of_path(Path::new("a.YAML")), MapFormat::Nav2);
        assert_eq!(MapFormat::of_path(Path::new("a.rpm")), MapFormat::Rpm);
        assert_eq!(MapFormat::of_path(Path::new("a")), MapFormat::Rpm);
    }
}
