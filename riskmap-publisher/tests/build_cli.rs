//! `riskmap-publisher build` and `render` end to end: outputs in every format, the real input
//! files, and the error messages for bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::formats::{LoadOptions, asc, rpm};
use common::riskmodel::{CityParams, builtin_city};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_riskmap-publisher"))
}

fn real(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/real")
        .join(rel)
}

fn repo(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(rel)
}

const OSM: &str = "osm/osmnx_planet_10.068_48.135_10.071_48.137.osm";
const ED269: &str = "geozones/interuss_che_cis_sample_ed269.json";

fn run(args: &[&str]) -> Output {
    bin()
        .args(args)
        .env("RUST_LOG", "error")
        .output()
        .expect("binary runs")
}

fn ok_json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "exit {:?}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON line on stdout")
}

fn fails_with(out: &Output, needles: &[&str]) {
    assert!(
        !out.status.success(),
        "should fail; stdout {}",
        String::from_utf8_lossy(&out.stdout)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}:\n{err}");
    }
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

#[test]
fn no_inputs_builds_the_builtin_city_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("city.rpm");
    let j = ok_json(&run(&["build", "--out", p(&out)]));
    assert_eq!(
        (j["width"].as_u64(), j["height"].as_u64()),
        (Some(400), Some(300))
    );
    let grid = rpm::parse(
        &std::fs::read(&out).unwrap(),
        "city.rpm",
        &LoadOptions::default(),
    )
    .unwrap();
    let want = builtin_city(&CityParams::default()).risk_grid();
    assert_eq!(grid, want);
    assert_eq!(
        j["no_fly_cells"].as_u64().unwrap() as usize,
        want.no_fly_count()
    );
}

#[test]
fn osm_only_covers_the_file_bounds_and_writes_asc_and_yaml() {
    let dir = tempfile::tempdir().unwrap();
    let asc_out = dir.path().join("town.asc");
    let osm = real(OSM);
    let j = ok_json(&run(&[
        "build",
        "--osm",
        p(&osm),
        "--cell-size-m",
        "5",
        "--out",
        p(&asc_out),
    ]));
    // Bounds 48.135..48.137 N, 10.068..10.071 E: 223 m x 222 m -> 45 x 45 cells of 5 m.
    assert_eq!(
        (j["width"].as_u64(), j["height"].as_u64()),
        (Some(45), Some(45))
    );
    assert_eq!(j["geo"][0].as_f64(), Some(48.135));
    assert!(j["buildings"].as_u64().unwrap() >= 30);
    let g = asc::parse(
        &std::fs::read(&asc_out).unwrap(),
        "town.asc",
        &LoadOptions::default(),
    )
    .unwrap()
    .grid;
    assert_eq!((g.width(), g.height()), (45, 45));
    // At 60 m no building (6-10 m) is an obstacle; at 5 m they all are.
    assert_eq!(j["obstacle_cells"].as_u64(), Some(0));
    let yaml = dir.path().join("town.yaml");
    let j = ok_json(&run(&[
        "build",
        "--osm",
        p(&osm),
        "--altitude-m",
        "5",
        "--out",
        p(&yaml),
    ]));
    assert!(j["obstacle_cells"].as_u64().unwrap() > 20);
    assert_eq!(j["no_fly_cells"], j["obstacle_cells"]);
    let y = std::fs::read_to_string(&yaml).unwrap();
    assert!(
        y.contains("image: town.pgm") && y.contains("mode: scale"),
        "{y}"
    );
    assert!(
        std::fs::read(dir.path().join("town.pgm"))
            .unwrap()
            .starts_with(b"P5\n45 45\n255\n")
    );
}

#[test]
fn ed269_zone_on_a_grid_around_geneva() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("geneva.toml");
    std::fs::write(
        &cfg,
        format!(
            "cell_size_m = 10\n[grid]\norigin_lat = 46.205\norigin_lon = 6.160\nwidth_m = 1500\nheight_m = 1800\n\
             [geozones]\nfiles = [{:?}]\n",
            real(ED269)
        ),
    )
    .unwrap();
    let out = dir.path().join("g.rpm");
    let j = ok_json(&run(&["build", "--config", p(&cfg), "--out", p(&out)]));
    assert_eq!(j["zones_painted"], serde_json::json!(["LSXX"]));
    let zone_cells = j["zone_cells"].as_u64().unwrap();
    // The quadrilateral covers 0.133 km2 (shoelace on a local plane) -> ~1331 cells of 100 m2.
    assert!((1290..1370).contains(&zone_cells), "{zone_cells}");
    // Authorised: nothing painted.
    std::fs::write(
        &cfg,
        format!(
            "cell_size_m = 10\n[grid]\norigin_lat = 46.205\norigin_lon = 6.160\nwidth_m = 1500\nheight_m = 1800\n\
             [geozones]\nfiles = [{:?}]\nauthorised = [\"LSXX\"]\n",
            real(ED269)
        ),
    )
    .unwrap();
    let j = ok_json(&run(&["build", "--config", p(&cfg), "--out", p(&out)]));
    assert_eq!(j["zone_cells"].as_u64(), Some(0));
    assert_eq!(j["zones_skipped"], serde_json::json!(["LSXX"]));
}

/// Two zones under one id: both painted, and the build warns that authorising the id would
/// lift both. A file without zones is warned about too.
#[test]
fn zones_sharing_an_id_or_no_zones_are_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("g.toml");
    let zones = dir.path().join("z.geojson");
    let feature = |lon: f64| {
        format!(
            r#"{{"type": "Feature", "properties": {{"id": "Z"}}, "geometry": {{"type": "Polygon",
              "coordinates": [[[{lon}, 46.206], [{}, 46.206], [{}, 46.207], [{lon}, 46.206]]]}}}}"#,
            lon + 0.002,
            lon + 0.002
        )
    };
    std::fs::write(
        &zones,
        format!(
            r#"{{"type": "FeatureCollection", "features": [{}, {}]}}"#,
            feature(6.161),
            feature(6.170)
        ),
    )
    .unwrap();
    let grid = "cell_size_m = 10\n[grid]\norigin_lat = 46.205\norigin_lon = 6.160\nwidth_m = 1500\nheight_m = 1800\n";
    std::fs::write(&cfg, format!("{grid}[geozones]\nfiles = [{zones:?}]\n")).unwrap();
    let out = dir.path().join("g.rpm");
    let j = ok_json(&run(&["build", "--config", p(&cfg), "--out", p(&out)]));
    assert_eq!(j["warnings"], 1, "{j}");
    assert!(j["zone_cells"].as_u64().unwrap() > 0, "{j}");
    let o = bin()
        .args(["build", "--config", p(&cfg), "--out", p(&out)])
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("zone id \"Z\" is used by 2 zones: authorising it lifts all of them"),
        "{err}"
    );
    std::fs::write(&zones, r#"{"type": "FeatureCollection", "features": []}"#).unwrap();
    let j = ok_json(&run(&["build", "--config", p(&cfg), "--out", p(&out)]));
    assert_eq!(j["warnings"], 1, "{j}");
}

#[test]
fn population_grid_with_stated_unit() {
    let dir = tempfile::tempdir().unwrap();
    let asc_in = dir.path().join("pop.asc");
    // 2 x 2 pixels of 0.002 deg over the OSM town, 20000 and 5000 people per km2.
    std::fs::write(
        &asc_in,
        "ncols 2\nnrows 2\nxllcorner 10.068\nyllcorner 48.134\ncellsize 0.002\nNODATA_value -1\n20000 5000\n5000 20000\n",
    )
    .unwrap();
    let osm = real(OSM);
    let out = dir.path().join("t.rpm");
    let j = ok_json(&run(&[
        "build",
        "--osm",
        p(&osm),
        "--population",
        p(&asc_in),
        "--population-unit",
        "people_per_km2",
        "--out",
        p(&out),
    ]));
    assert_eq!(j["population_cells"].as_u64(), Some(45 * 45));
    // Unknown and missing units are errors naming the file / option and the field.
    let r = run(&[
        "build",
        "--osm",
        p(&osm),
        "--population",
        p(&asc_in),
        "--population-unit",
        "people_per_acre",
        "--out",
        p(&out),
    ]);
    fails_with(
        &r,
        &["--population-unit", "population.unit", "people_per_acre"],
    );
    let r = run(&[
        "build",
        "--osm",
        p(&osm),
        "--population",
        p(&asc_in),
        "--out",
        p(&out),
    ]);
    fails_with(&r, &["pop.asc", "unit is not stated"]);
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "[population]\nunit = \"per_furlong\"\n").unwrap();
    let r = run(&[
        "build",
        "--config",
        p(&cfg),
        "--osm",
        p(&osm),
        "--population",
        p(&asc_in),
        "--out",
        p(&out),
    ]);
    fails_with(&r, &["c.toml", "population.unit", "per_furlong"]);
}

#[test]
fn census_table_mapped_onto_polygons() {
    let dir = tempfile::tempdir().unwrap();
    // One ward polygon over the west half of the OSM town, carrying a real ward code.
    let areas = dir.path().join("wards.geojson");
    std::fs::write(
        &areas,
        r#"{"type": "FeatureCollection", "features": [{"type": "Feature",
            "properties": {"code": "S13002715"},
            "geometry": {"type": "Polygon", "coordinates": [[[10.067, 48.134], [10.0695, 48.134],
              [10.0695, 48.138], [10.067, 48.138], [10.067, 48.134]]]}}]}"#,
    )
    .unwrap();
    let cfg = dir.path().join("census.toml");
    std::fs::write(
        &cfg,
        format!(
            "[osm]\nfile = {:?}\n[population]\ntable = {:?}\ntable_unit = \"people_per_ha\"\nareas = \"wards.geojson\"\n",
            real(OSM),
            real("population/uk_wards_2011_density.csv")
        ),
    )
    .unwrap();
    let out = dir.path().join("c.rpm");
    let j = ok_json(&run(&["build", "--config", p(&cfg), "--out", p(&out)]));
    // Half of the 45 x 45 cells (x < ~111 m of 223 m): about 22-23 columns.
    let cells = j["population_cells"].as_u64().unwrap();
    assert!((45 * 21..=45 * 24).contains(&cells), "{cells}");
    // Without table_unit the config is refused, naming the key.
    std::fs::write(
        &cfg,
        format!(
            "[osm]\nfile = {:?}\n[population]\ntable = {:?}\nareas = \"wards.geojson\"\n",
            real(OSM),
            real("population/uk_wards_2011_density.csv")
        ),
    )
    .unwrap();
    fails_with(
        &run(&["build", "--config", p(&cfg), "--out", p(&out)]),
        &["census.toml", "table_unit"],
    );
}

#[test]
fn profiles_change_the_map() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.rpm");
    let b = dir.path().join("b.rpm");
    let ja = ok_json(&run(&["build", "--out", p(&a)]));
    let sulsa = repo("data/aircraft/sulsa-v2.toml");
    let jb = ok_json(&run(&["build", "--profile", p(&sulsa), "--out", p(&b)]));
    assert_eq!(jb["profile"], "Sulsa v2");
    // Sulsa's 0.05 failures per hour put most populated cells above 1e-6 per hour.
    assert!(jb["no_fly_cells"].as_u64() > ja["no_fly_cells"].as_u64());
}

#[test]
fn bad_inputs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.rpm");
    let out_s = p(&out);
    // Sizes the builder cannot hold or the risk grid refuses: a clear error before any
    // layer is allocated (they used to abort on the allocation, or panic at the end).
    fails_with(
        &run(&[
            "build",
            "--osm",
            p(&real(OSM)),
            "--cell-size-m",
            "1e6",
            "--out",
            out_s,
        ]),
        &[
            "--cell-size-m",
            "1e6 m is outside the supported range [0.001 m, 100000 m]",
        ],
    );
    fails_with(
        &run(&[
            "build",
            "--osm",
            p(&real(OSM)),
            "--cell-size-m",
            "0.01",
            "--out",
            out_s,
        ]),
        &["cells of 0.01 m", "is too large: at most 134217728 cells"],
    );
    let big = dir.path().join("big.toml");
    std::fs::write(&big, "[city]\nwidth_m = 200000.0\nheight_m = 200000.0\n").unwrap();
    fails_with(
        &run(&["build", "--config", p(&big), "--out", out_s]),
        &[
            "the map of 40000 x 40000 cells of 5 m",
            "at most 134217728 cells",
        ],
    );
    let world = dir.path().join("world.osm");
    std::fs::write(
        &world,
        "<osm version=\"0.6\">\n<bounds minlat=\"-80\" minlon=\"-170\" maxlat=\"80\" maxlon=\"170\"/>\n</osm>\n",
    )
    .unwrap();
    fails_with(
        &run(&["build", "--osm", p(&world), "--out", out_s]),
        &[
            "world.osm: the map extent",
            "at most 1000 km fit one local plane",
        ],
    );
    let bh = dir.path().join("bh.toml");
    std::fs::write(&bh, "[osm]\ndefault_building_height_m = -3.0\n").unwrap();
    fails_with(
        &run(&[
            "build",
            "--config",
            p(&bh),
            "--osm",
            p(&real(OSM)),
            "--out",
            out_s,
        ]),
        &[
            "bh.toml: field `osm.default_building_height_m`: must be a positive number of metres, got -3",
        ],
    );
    let nan = dir.path().join("nan.toml");
    std::fs::write(&nan, "ground_amsl_m = nan\n").unwrap();
    fails_with(
        &run(&["build", "--config", p(&nan), "--out", out_s]),
        &["nan.toml: field `ground_amsl_m`: must be a finite number of metres, got NaN"],
    );
    // Malformed XML.
    let text = std::fs::read_to_string(real(OSM)).unwrap();
    let bad_osm = dir.path().join("bad.osm");
    std::fs::write(&bad_osm, &text[..text.len() / 2]).unwrap();
    fails_with(
        &run(&["build", "--osm", p(&bad_osm), "--out", out_s]),
        &["bad.osm", "line"],
    );
    // Malformed JSON.
    let bad_json = dir.path().join("bad.json");
    std::fs::write(&bad_json, "{\"UASZoneList\": [ {\"identifier\": ").unwrap();
    fails_with(
        &run(&["build", "--geozones", p(&bad_json), "--out", out_s]),
        &["bad.json", "line 1"],
    );
    // A zone with a broken field.
    let z = std::fs::read_to_string(real(ED269))
        .unwrap()
        .replace("\"uomDimensions\": \"M\"", "\"uomDimensions\": \"NM\"");
    let bad_zone = dir.path().join("zone.json");
    std::fs::write(&bad_zone, z).unwrap();
    fails_with(
        &run(&["build", "--geozones", p(&bad_zone), "--out", out_s]),
        &["zone.json", "UASZoneList[0].geometry[0].uomDimensions"],
    );
    // Zones entirely outside the map (Geneva zone on the built-in city at Turin).
    fails_with(
        &run(&["build", "--geozones", p(&real(ED269)), "--out", out_s]),
        &[
            "interuss_che_cis_sample_ed269.json",
            "outside the map",
            "LSXX",
        ],
    );
    // Impossible parameters.
    let neg = dir.path().join("neg.toml");
    std::fs::write(
        &neg,
        std::fs::read_to_string(repo("data/aircraft/sulsa-v2.toml"))
            .unwrap()
            .replace("mass_kg = 3.0", "mass_kg = -3.0"),
    )
    .unwrap();
    fails_with(
        &run(&["build", "--profile", p(&neg), "--out", out_s]),
        &["neg.toml", "mass_kg", "-3"],
    );
    fails_with(
        &run(&["build", "--cell-size-m=-1", "--out", out_s]),
        &["cell-size-m", "-1"],
    );
    fails_with(
        &run(&["build", "--altitude-m=0", "--out", out_s]),
        &["altitude_m"],
    );
    let cfg = dir.path().join("typo.toml");
    std::fs::write(&cfg, "[model]\naltitude = 60\n").unwrap();
    fails_with(
        &run(&["build", "--config", p(&cfg), "--out", out_s]),
        &["typo.toml", "line 2", "altitude"],
    );
    std::fs::write(&cfg, "[land_use.lava]\nsheltering = 1\n").unwrap();
    fails_with(
        &run(&["build", "--config", p(&cfg), "--out", out_s]),
        &["typo.toml", "land_use.lava"],
    );
    let missing = dir.path().join("nope.osm");
    fails_with(
        &run(&["build", "--osm", p(&missing), "--out", out_s]),
        &["nope.osm", "cannot read"],
    );
}

#[test]
fn render_png_and_svg() {
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("c.rpm");
    ok_json(&run(&["build", "--out", p(&map)]));
    let png_out = dir.path().join("c.png");
    let r = run(&["render", "--map", p(&map), "--out", p(&png_out)]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let bytes = std::fs::read(&png_out).unwrap();
    assert!(bytes.starts_with(&[0x89, b'P', b'N', b'G']));
    // IHDR: width and height (400 x 300 cells at 2 px + margins + legend).
    let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    assert_eq!((w, h), (824, 684));
    let svg_out = dir.path().join("c.svg");
    let r = run(&["render", "--map", p(&map), "--out", p(&svg_out)]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let svg = std::fs::read_to_string(&svg_out).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    for needle in [
        "id=\"legend\"",
        "1 (no-fly)",
        "id=\"scale-bar\"",
        "500 m",
        "data:image/png;base64,",
    ] {
        assert!(svg.contains(needle), "{needle}");
    }
    // The asc written by build renders too; a bad extension is an error.
    let asc_map = dir.path().join("c.asc");
    ok_json(&run(&["build", "--out", p(&asc_map)]));
    assert!(
        run(&["render", "--map", p(&asc_map), "--out", p(&png_out)])
            .status
            .success()
    );
    fails_with(
        &run(&[
            "render",
            "--map",
            p(&map),
            "--out",
            p(&dir.path().join("c.gif")),
        ]),
        &["c.gif", "png or .svg"],
    );
    let junk = dir.path().join("junk.rpm");
    std::fs::write(&junk, b"not a map").unwrap();
    fails_with(
        &run(&["render", "--map", p(&junk), "--out", p(&png_out)]),
        &["junk.rpm"],
    );
}
