//! Map formats: the real fixtures load, writers round-trip, and every malformed input is a
//! clear error naming the file, the place and the field — never a panic.

use std::path::PathBuf;

use common::formats::{FormatError, LoadOptions, Location, asc, movingai, nav2, rpm};
use common::geo::GeoRef;
use common::rng::SplitMix64;
use common::{Cell, RiskGrid};

fn shared(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data")
        .join(rel)
}

fn opts() -> LoadOptions {
    LoadOptions::default()
}

/// A random grid with no-fly blocks, values already on the f32 grid.
fn random_grid(w: u32, h: u32, seed: u64) -> RiskGrid {
    let mut rng = SplitMix64::new(seed);
    let mut v: Vec<f32> = (0..w * h)
        .map(|_| rng.range_f64(0.01, 0.99) as f32)
        .collect();
    for _ in 0..3 {
        let (x0, y0) = (rng.below(w as u64) as u32, rng.below(h as u64) as u32);
        for y in y0..(y0 + 3).min(h) {
            for x in x0..(x0 + 4).min(w) {
                v[(y * w + x) as usize] = 1.0;
            }
        }
    }
    RiskGrid::new(w, h, 2.5, 0.01, v).unwrap()
}

fn msg<T: std::fmt::Debug>(r: Result<T, FormatError>) -> (FormatError, String) {
    let e = r.unwrap_err();
    let s = e.to_string();
    (e, s)
}

// ---------------------------------------------------------------- all text formats

#[test]
fn text_files_with_a_byte_order_mark_load() {
    // Editors on Windows save UTF-8 with a leading BOM (EF BB BF); it is not part of the
    // first key.
    let bom = |s: &str| [b"\xEF\xBB\xBF".as_slice(), s.as_bytes()].concat();
    let g = movingai::parse_map(&bom(SMALL_MAP), "s.map", &opts()).unwrap();
    let plain = movingai::parse_map(SMALL_MAP.as_bytes(), "s.map", &opts()).unwrap();
    assert_eq!(g, plain);
    let a = "ncols 2\nnrows 1\nxllcorner 3\nyllcorner 4\ncellsize 5\n0.25 -9999\n";
    let g = asc::parse(&bom(a), "b.asc", &opts()).unwrap();
    assert_eq!(g, asc::parse(a.as_bytes(), "b.asc", &opts()).unwrap());
    assert_eq!((g.xll_corner, g.yll_corner), (3.0, 4.0));
    assert_eq!(g.grid.risk(Cell::new(0, 0)), 0.25);
    let s = movingai::parse_scen(&bom("version 1\n0 s.map 3 2 0 0 1 1 1\n"), "s.scen").unwrap();
    assert_eq!(s.len(), 1);
    let px = [b"P5\n2 1\n255\n".to_vec(), vec![255, 0]].concat();
    let yaml = bom(&yaml_with("m.pgm", ""));
    let m = nav2::parse(&yaml, "m.yaml", &opts(), move |_| Ok(px.clone())).unwrap();
    assert_eq!(m.grid.values(), &[0.5, 1.0]);
    assert_eq!(m.meta.origin, [1.0, 2.0, 0.0]);
}

#[test]
fn a_short_file_announcing_a_huge_grid_fails_without_reserving_it() {
    // 65536 x 32768 cells would be 8 GiB of f32; the readers reserve no more than the file
    // can hold, so these few bytes fail with an error instead of aborting under a memory
    // limit (checked with `ulimit -v 4000000`).
    let m = "type octile\nheight 32768\nwidth 65536\nmap\n..\n";
    let (_, got) = msg(movingai::parse_map(m.as_bytes(), "h.map", &opts()));
    assert_eq!(
        got,
        "h.map: line 5: wrong dimensions: row 0: 2 characters, the header says width 65536"
    );
    let a = "ncols 65536\nnrows 32768\nxllcorner 0\nyllcorner 0\ncellsize 1\n";
    let (_, got) = msg(asc::parse(a.as_bytes(), "h.asc", &opts()));
    assert_eq!(
        got,
        "h.asc: line 5: truncated file: row 0, column 0: 0 values, the header announces 32768 x 65536 = 2147483648"
    );
}

// ---------------------------------------------------------------- Moving AI .map / .scen

const SMALL_MAP: &str = "type octile\nheight 2\nwidth 3\nmap\n..@\nT.G\n";

#[test]
fn movingai_map_options() {
    let o = LoadOptions {
        uniform_risk: 0.2,
        cell_size_m: Some(5.0),
        r_min: None,
    };
    let g = movingai::parse_map(SMALL_MAP.as_bytes(), "s.map", &o).unwrap();
    assert_eq!(g.cell_size_m(), 5.0);
    assert_eq!(g.risk(Cell::new(0, 0)), 0.2f32 as f64);
    assert_eq!(g.min_flyable_risk(), 0.2f32 as f64);
    assert!(g.is_no_fly(Cell::new(2, 0)) && g.is_no_fly(Cell::new(0, 1)));
    assert!(!g.is_no_fly(Cell::new(2, 1)));
    // A uniform risk below the default floor is kept, not floored away.
    let o = LoadOptions {
        uniform_risk: 0.001,
        ..opts()
    };
    let g = movingai::parse_map(SMALL_MAP.as_bytes(), "s.map", &o).unwrap();
    assert_eq!(g.risk(Cell::new(0, 0)), 0.001f32 as f64);
}

#[test]
fn movingai_map_malformed() {
    let cases: &[(&str, &str)] = &[
        (
            "type octile\nheight 2\nwidth 3\n",
            "m.map: line 4: truncated file: map: the header never reaches the `map` line",
        ),
        (
            "type octile\nheight 2\nmap\n...\n...\n",
            "m.map: line 3: bad header: width: missing",
        ),
        (
            "height 2\nwidth 3\nmap\n...\n...\n",
            "m.map: line 3: bad header: type: missing `type octile`",
        ),
        (
            "type octile\nheight two\nwidth 3\nmap\n",
            "m.map: line 2: bad value \"two\" for height: expected a positive whole number of cells",
        ),
        (
            "type octile\nheight 0\nwidth 3\nmap\n",
            "m.map: line 2: bad value \"0\" for height: must be at least 1",
        ),
        (
            "type hex\nheight 2\nwidth 3\nmap\n",
            "m.map: line 1: bad header: type: \"hex\" is not supported (only `octile`)",
        ),
        (
            "type octile\nheight 2\nheight 2\nwidth 3\nmap\n",
            "m.map: line 3: bad header: height: repeated",
        ),
        (
            "type\nheight 2\nwidth 3\nmap\n...\n...\n",
            "m.map: line 1: bad header: type: has no value",
        ),
        (
            "type octile\nHeight\nwidth 3\nmap\n...\n...\n",
            "m.map: line 2: bad header: height: has no value",
        ),
        (
            "type octile\nheight 2\nwidth \nmap\n...\n...\n",
            "m.map: line 3: bad header: width: has no value",
        ),
        (
            "type octile\nheight 2\nwidth 3\nsize 4\nmap\n",
            "m.map: line 4: bad header: size: unexpected line \"size 4\": expected `type octile`, `height H`, `width W` or `map`",
        ),
        (
            "type octile\nheight 2\nwidth 3\nmap\n...\n..\n",
            "m.map: line 6: wrong dimensions: row 1: 2 characters, the header says width 3",
        ),
        (
            "type octile\nheight 2\nwidth 3\nmap\n...\n....\n",
            "m.map: line 6: wrong dimensions: row 1: 4 characters, the header says width 3",
        ),
        (
            "type octile\nheight 3\nwidth 3\nmap\n...\n...\n",
            "m.map: line 7: truncated file: height: 2 rows, the header says height 3",
        ),
        (
            "type octile\nheight 2\nwidth 3\nmap\n...\n...\n...\n",
            "m.map: line 7: wrong dimensions: height: more than the 2 rows the header announces",
        ),
        (
            "type octile\nheight 2\nwidth 3\nmap\n...\n\n...\n",
            "m.map: line 6: wrong dimensions: row 1: 0 characters, the header says width 3",
        ),
    ];
    for (text, want) in cases {
        let (_, got) = msg(movingai::parse_map(text.as_bytes(), "m.map", &opts()));
        assert_eq!(&got, want, "input {text:?}");
    }
    let (e, _) = msg(movingai::parse_map(
        b"type octile\n\xff\n",
        "m.map",
        &opts(),
    ));
    assert!(
        matches!(
            e,
            FormatError::BadValue {
                at: Location::Line(2),
                ..
            }
        ),
        "{e}"
    );
    for bad in [0.0, 1.0, 0.999_999_99, -0.5, f64::NAN] {
        let o = LoadOptions {
            uniform_risk: bad,
            ..opts()
        };
        let (e, s) = msg(movingai::parse_map(SMALL_MAP.as_bytes(), "m.map", &o));
        assert!(matches!(e, FormatError::BadOption { .. }), "{s}");
        assert!(s.starts_with("m.map: invalid option uniform risk"), "{s}");
    }
    let o = LoadOptions {
        uniform_risk: 0.999_999_99,
        ..opts()
    };
    assert_eq!(
        msg(movingai::parse_map(SMALL_MAP.as_bytes(), "m.map", &o)).1,
        "m.map: invalid option uniform risk: 0.99999999 rounds to 1 (no-fly) in the map's 32-bit cells: at most 0.99999994"
    );
    // Trailing blank lines and a missing final newline are fine.
    for ok in [
        "type octile\nheight 1\nwidth 2\nmap\n..",
        "type octile\nheight 1\nwidth 2\nmap\n..\n\n\n",
        "type octile\r\nheight 1\r\nwidth 2\r\nmap\r\n..\r\n",
    ] {
        let g = movingai::parse_map(ok.as_bytes(), "m.map", &opts()).unwrap();
        assert_eq!((g.width(), g.height()), (2, 1), "{ok:?}");
    }
}

#[test]
fn movingai_scen_malformed() {
    let line = "0\tm.map\t3\t2\t0\t0\t1\t1\t1.41421356";
    let good = format!("version 1\n{line}\n");
    let s = movingai::parse_scen(good.as_bytes(), "m.scen").unwrap();
    assert_eq!(s.len(), 1);
    assert_eq!((s[0].start, s[0].goal), (Cell::new(0, 0), Cell::new(1, 1)));
    assert_eq!(s[0].line, 2);
    assert_eq!(s[0].printed_unit(), 1e-8);
    let cases: Vec<(String, &str)> = vec![
        (
            String::new(),
            "m.scen: line 1: truncated file: version: empty file, expected a `version 1` line",
        ),
        (
            format!("{line}\n"),
            "m.scen: line 1: bad header: version: expected `version 1` or `version 1.0`, got \"0\\tm.map\\t3\\t2\\t0\\t0\\t1\\t1\\t1.41421356\"",
        ),
        (
            "version 2\n".into(),
            "m.scen: line 1: bad header: version: expected `version 1` or `version 1.0`, got \"version 2\"",
        ),
        (
            "version 1\n0\tm.map\t3\t2\t0\t0\t1\t1\n".into(),
            "m.scen: line 2: wrong dimensions: fields: 8 fields, expected 9 (bucket, map, width, height, start x, start y, goal x, goal y, optimal length)",
        ),
        (
            "version 1\n0 m.map 3 2 x 0 1 1 1.4\n".into(),
            "m.scen: line 2: bad value \"x\" for start x: expected a whole number",
        ),
        (
            "version 1\n0 m.map 3 2 0 0 1 1 long\n".into(),
            "m.scen: line 2: bad value \"long\" for optimal length: expected a number",
        ),
        (
            "version 1\n0 m.map 3 2 0 0 1 1 -1\n".into(),
            "m.scen: line 2: bad value \"-1\" for optimal length: must be a finite number >= 0",
        ),
        (
            "version 1\n0 m.map 3 2 0 0 3 1 2\n".into(),
            "m.scen: line 2: bad value \"(3, 1)\" for goal: outside the 3 x 2 map the line names",
        ),
    ];
    for (text, want) in &cases {
        let (_, got) = msg(movingai::parse_scen(text.as_bytes(), "m.scen"));
        assert_eq!(&got, want, "input {text:?}");
    }
}

// ---------------------------------------------------------------- ESRI ASCII grid

#[test]
fn asc_round_trip_is_exact() {
    let g = random_grid(17, 9, 7);
    let text = asc::write(&g, 400000.0, 5000000.0);
    let back = asc::parse(text.as_bytes(), "r.asc", &opts()).unwrap();
    assert_eq!(back.grid, g);
    assert_eq!((back.xll_corner, back.yll_corner), (400000.0, 5000000.0));
    assert!(text.contains("NODATA_value -9999"));
}

#[test]
fn asc_header_variants() {
    let a = "NCOLS 3\nNROWS 2\nXLLCENTER 1.0\nYLLCENTER 2.0\nCELLSIZE 2\nNODATA_VALUE -1\n\
             0.1 0.2 -1\n1 0.5 0.0\n";
    let g = asc::parse(a.as_bytes(), "a.asc", &opts()).unwrap();
    assert_eq!((g.xll_corner, g.yll_corner), (0.0, 1.0));
    assert_eq!(g.grid.cell_size_m(), 2.0);
    assert!(g.grid.is_no_fly(Cell::new(2, 0)));
    assert!(g.grid.is_no_fly(Cell::new(0, 1)));
    assert_eq!(
        g.grid.risk(Cell::new(2, 1)),
        0.01f32 as f64,
        "0 floored to r_min"
    );
    // CRLF; NODATA default -9999.
    let b = "ncols 3\r\nnrows 2\r\nxllcorner -4\r\nyllcorner 0\r\ncellsize 1\r\n\
             0.1 0.2 -9999\r\n0.3 0.4 0.5\r\n";
    let g = asc::parse(b.as_bytes(), "b.asc", &opts()).unwrap();
    assert_eq!((g.xll_corner, g.yll_corner), (-4.0, 0.0));
    assert!(g.grid.is_no_fly(Cell::new(2, 0)));
    assert_eq!(g.grid.risk(Cell::new(2, 1)), 0.5);
    // r_min option.
    let o = LoadOptions {
        r_min: Some(0.3),
        ..opts()
    };
    let g = asc::parse(b.as_bytes(), "b.asc", &o).unwrap();
    assert_eq!(g.grid.risk(Cell::new(0, 0)), 0.3f32 as f64);
}

#[test]
fn asc_malformed() {
    let h = "ncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 5\n";
    let cases: Vec<(String, &str)> = vec![
        (
            "nrows 2\ncellsize 5\n0.1 0.1\n0.1 0.1\n".into(),
            "a.asc: line 2: bad header: ncols: missing",
        ),
        (
            "ncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\n0.1 0.1\n0.1 0.1\n".into(),
            "a.asc: line 4: bad header: cellsize: missing",
        ),
        (
            "ncols 2\nnrows 2\nyllcorner 0\ncellsize 5\n0.1 0.1\n0.1 0.1\n".into(),
            "a.asc: line 4: bad header: xllcorner: missing (or xllcenter)",
        ),
        (
            "ncols 2\nnrows 2\nxllcenter 0\ncellsize 5\n0.1 0.1\n0.1 0.1\n".into(),
            "a.asc: line 4: bad header: yllcorner: missing (or yllcenter)",
        ),
        (
            "ncols 2\nncols 2\n".into(),
            "a.asc: line 2: bad header: ncols: repeated",
        ),
        (
            "ncols 2\nnrows 2\ncellsize 5\nprojection utm\n".into(),
            "a.asc: line 4: bad header: projection: unknown key: expected ncols, nrows, xllcorner/xllcenter, yllcorner/yllcenter, cellsize or NODATA_value",
        ),
        (
            "ncols 2\nnrows 2\ndx 5\n".into(),
            "a.asc: line 3: bad header: dx: non-square cells are not supported: use one `cellsize`",
        ),
        (
            "ncols two\n".into(),
            "a.asc: line 1: bad value \"two\" for ncols: expected a positive whole number",
        ),
        (
            "ncols 2\nnrows 2\ncellsize 0\n".into(),
            "a.asc: line 3: bad value \"0\" for cellsize: must be a positive number of metres",
        ),
        (
            "ncols\n".into(),
            "a.asc: line 1: bad header: ncols: has no value",
        ),
        (
            format!("{h}0.1 0.2\n"),
            "a.asc: line 7: truncated file: row 1, column 0: 2 values, the header announces 2 x 2 = 4",
        ),
        (
            format!("{h}0.1 0.2\n0.3\n"),
            "a.asc: line 7: wrong dimensions: row 1: 1 value, the header says ncols 2 (one row per line)",
        ),
        (
            format!("{h}0.1 0.2\n0.3 0.4\n0.5\n"),
            "a.asc: line 8: wrong dimensions: nrows x ncols: more than the 2 x 2 = 4 values the header announces",
        ),
        (
            format!("{h}0.1 0.2\n0.3 1.5\n"),
            "a.asc: line 7: bad value \"1.5\" for row 1, column 1: a risk-cost must be in [0, 1] (or NODATA -9999)",
        ),
        (
            format!("{h}0.1 -0.2\n0.3 0.4\n"),
            "a.asc: line 6: bad value \"-0.2\" for row 0, column 1: a risk-cost must be in [0, 1] (or NODATA -9999)",
        ),
        (
            format!("{h}0.1 0.2\nnan 0.4\n"),
            "a.asc: line 7: bad value \"nan\" for row 1, column 0: a risk-cost must be in [0, 1] (or NODATA -9999)",
        ),
        (
            format!("{h}0.1 0.2\n0.3 high\n"),
            "a.asc: line 7: bad value \"high\" for row 1, column 1: expected a risk-cost in [0, 1] or NODATA",
        ),
    ];
    for (text, want) in &cases {
        let (_, got) = msg(asc::parse(text.as_bytes(), "a.asc", &opts()));
        assert_eq!(&got, want, "input {text:?}");
    }
}

#[test]
fn asc_holds_one_row_per_line() {
    let head = |ncols: u32, nrows: u32| {
        format!("ncols {ncols}\nnrows {nrows}\nxllcorner 0\nyllcorner 0\ncellsize 1\n")
    };
    let line = |k: usize| vec!["0.5"; k].join(" ") + "\n";
    let cases: Vec<(String, &str)> = vec![
        // The right number of values under a transposed header: 4 lines of 5 are not
        // 5 rows of 4.
        (
            head(4, 5) + &line(5).repeat(4),
            "a.asc: line 6: wrong dimensions: row 0: 5 values, the header says ncols 4 (one row per line)",
        ),
        // Uneven lines that add up to 4 rows of 5.
        (
            head(5, 4) + &line(6) + &line(4) + &line(5) + &line(5),
            "a.asc: line 6: wrong dimensions: row 0: 6 values, the header says ncols 5 (one row per line)",
        ),
        (
            head(2, 2) + &line(2) + &line(3),
            "a.asc: line 7: wrong dimensions: row 1: 3 values, the header says ncols 2 (one row per line)",
        ),
        // A row wrapped over two lines.
        (
            head(2, 2) + "0.1\n0.2\n0.3 0.4\n",
            "a.asc: line 6: wrong dimensions: row 0: 1 value, the header says ncols 2 (one row per line)",
        ),
    ];
    for (text, want) in &cases {
        let (_, got) = msg(asc::parse(text.as_bytes(), "a.asc", &opts()));
        assert_eq!(&got, want, "input {text:?}");
    }
    // Tabs, runs of spaces and blank lines between rows are fine.
    let ok = head(3, 2) + "\n0.1\t0.2  0.3\n\n  0.4 0.5\t0.6 \n\n";
    let g = asc::parse(ok.as_bytes(), "a.asc", &opts()).unwrap();
    assert_eq!(g.grid.values(), &[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
}

// ---------------------------------------------------------------- Nav2 YAML + PGM / PNG

fn nav2_real(name: &str) -> nav2::Nav2Map {
    let dir = shared("real/nav2_maps");
    let yaml = std::fs::read(dir.join(name)).unwrap();
    nav2::parse(&yaml, name, &opts(), |img| {
        std::fs::read(dir.join(img)).map_err(|e| e.to_string())
    })
    .unwrap()
}

#[test]
fn nav2_real_maps_load() {
    // TenByTen: trinary (mode absent), thresholds 0.65 / 0.196.
    let m = nav2_real("TenByTen.yaml");
    assert_eq!(m.meta.mode, nav2::Mode::Trinary);
    assert_eq!((m.grid.width(), m.grid.height()), (10, 10));
    assert_eq!(m.grid.cell_size_m(), 1.0);
    let pgm = std::fs::read(shared("real/nav2_maps/TenByTen.pgm")).unwrap();
    let pixels = &pgm[pgm.len() - 100..];
    for (i, &px) in pixels.iter().enumerate() {
        let p = 1.0 - px as f64 / 255.0;
        let c = Cell::new(i as u32 % 10, i as u32 / 10);
        if p <= 0.196 {
            assert_eq!(m.grid.risk(c), 0.5, "{c}: free pixel {px}");
        } else {
            // Occupied (p >= 0.65) or unknown: both no-fly.
            assert!(m.grid.is_no_fly(c), "{c}: pixel {px}");
        }
    }
    assert!(m.grid.no_fly_count() > 0 && m.grid.no_fly_count() < 100);

    let keepout = nav2_real("depot_keepout.yaml");
    assert_eq!((keepout.grid.width(), keepout.grid.height()), (604, 307));
    assert_eq!(keepout.grid.cell_size_m(), 0.05);

    // depot_speed: scale mode with occupied 1.0, free 0.0: risk = 1 - grey / 255.
    let speed = nav2_real("depot_speed.yaml");
    assert_eq!(speed.meta.mode, nav2::Mode::Scale);
    for map in [&m, &keepout, &speed] {
        assert_eq!(map.meta.warnings, Vec::<String>::new(), "only known keys");
    }
    let pgm = std::fs::read(shared("real/nav2_maps/depot_speed.pgm")).unwrap();
    let pixels = &pgm[pgm.len() - 604 * 307..];
    for (i, &px) in pixels.iter().enumerate().step_by(37) {
        let c = Cell::new(i as u32 % 604, i as u32 / 604);
        let p = 1.0 - px as f64 / 255.0;
        if px == 0 {
            assert!(speed.grid.is_no_fly(c));
        } else {
            let want = (p as f32).max(0.01f32) as f64;
            assert!((speed.grid.risk(c) - want).abs() < 1e-6, "{c}: {px}");
        }
    }
}

fn yaml_with(image: &str, extra: &str) -> String {
    format!(
        "image: {image}\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n{extra}"
    )
}

fn load_with(yaml: &str, image: Vec<u8>) -> Result<nav2::Nav2Map, FormatError> {
    nav2::parse(yaml.as_bytes(), "m.yaml", &opts(), move |_| Ok(image))
}

#[test]
fn nav2_modes_negate_and_image_kinds() {
    // 4 pixels: white, black, mid-grey, near-white.
    let px = [255u8, 0, 128, 240];
    let p5 = [b"P5\n# c\n2 2\n255\n".to_vec(), px.to_vec()].concat();
    let p2 = b"P2\n2 2\n# comment\n255\n255 0\n128 240\n".to_vec();
    let tri = load_with(&yaml_with("m.pgm", ""), p5.clone()).unwrap();
    let tri2 = load_with(&yaml_with("m.pgm", ""), p2).unwrap();
    assert_eq!(tri.grid, tri2.grid, "P2 and P5 decode alike");
    let v = tri.grid.values();
    assert_eq!(v[0], 0.5);
    assert_eq!(v[1], 1.0);
    assert_eq!(v[2], 1.0, "unknown is no-fly");
    assert_eq!(v[3], 0.5);
    assert_eq!(tri.meta.origin, [1.0, 2.0, 0.0]);

    let neg = load_with(
        &yaml_with("m.pgm", "").replace("negate: 0", "negate: 1"),
        p5.clone(),
    )
    .unwrap();
    assert_eq!(neg.grid.values()[0], 1.0);
    assert_eq!(neg.grid.values()[1], 0.5);

    let scale = load_with(&yaml_with("m.pgm", "mode: scale\n"), p5.clone()).unwrap();
    let v = scale.grid.values();
    assert_eq!(v[0], 0.01, "free: risk 0 floored to r_min");
    assert_eq!(v[1], 1.0);
    let want = ((1.0 - 128.0 / 255.0 - 0.196) / (0.65 - 0.196)) as f32;
    assert!((v[2] - want).abs() < 1e-6, "{} vs {want}", v[2]);
    assert_eq!(v[3], 0.01);

    let raw_px = [b"P5\n2 2\n255\n".to_vec(), vec![0, 50, 100, 255]].concat();
    let raw = load_with(&yaml_with("m.pgm", "mode: raw\n"), raw_px).unwrap();
    assert_eq!(raw.grid.values(), &[0.01, 0.5, 1.0, 1.0]);

    // 16-bit P5.
    let p16 = [b"P5\n2 1\n65535\n".to_vec(), vec![0xff, 0xff, 0, 0]].concat();
    let m = load_with(&yaml_with("m.pgm", ""), p16).unwrap();
    assert_eq!(m.grid.values(), &[0.5, 1.0]);

    // PNG: grey, and RGBA with a transparent pixel (unknown -> no-fly).
    let png_grey = encode_png(2, 2, png::ColorType::Grayscale, &px);
    let g = load_with(&yaml_with("m.png", ""), png_grey).unwrap();
    assert_eq!(g.grid, tri.grid);
    let rgba = [
        255, 255, 255, 255, 0, 0, 0, 255, 255, 255, 255, 0, 240, 240, 240, 255,
    ];
    let png_rgba = encode_png(2, 2, png::ColorType::Rgba, &rgba);
    let g = load_with(&yaml_with("m.png", ""), png_rgba).unwrap();
    assert_eq!(g.grid.values(), &[0.5, 1.0, 1.0, 0.5]);
}

fn encode_png(w: u32, h: u32, color: png::ColorType, data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(color);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().unwrap();
        wr.write_image_data(data).unwrap();
    }
    out
}

#[test]
fn nav2_write_round_trips() {
    let g = random_grid(13, 7, 3).with_geo(Some(GeoRef {
        lat_deg: 45.0625,
        lon_deg: 7.6625,
        height_m: 240.0,
    }));
    let files = nav2::write(&g, "risk.pgm", nav2::WriteMode::Scale);
    assert!(files.yaml.contains("mode: scale"));
    let back = nav2::parse(files.yaml.as_bytes(), "w.yaml", &opts(), |name| {
        assert_eq!(name, "risk.pgm");
        Ok(files.pgm.clone())
    })
    .unwrap();
    assert_eq!(back.grid.geo(), g.geo());
    assert_eq!(
        back.meta.warnings,
        Vec::<String>::new(),
        "write uses known keys only"
    );
    assert_eq!(back.grid.cell_size_m(), g.cell_size_m());
    for (i, (&a, &b)) in g.values().iter().zip(back.grid.values()).enumerate() {
        if a >= 1.0 {
            assert_eq!(b, 1.0, "cell {i}");
        } else {
            // 8-bit grey: within half a grey level.
            assert!(
                b < 1.0 && (a - b).abs() <= 0.5 / 255.0 + 1e-6,
                "cell {i}: {a} -> {b}"
            );
        }
    }
    // Trinary keeps exactly the no-fly set.
    let files = nav2::write(&g, "risk.pgm", nav2::WriteMode::Trinary);
    let back = nav2::parse(files.yaml.as_bytes(), "w.yaml", &opts(), |_| {
        Ok(files.pgm.clone())
    })
    .unwrap();
    for (i, (&a, &b)) in g.values().iter().zip(back.grid.values()).enumerate() {
        assert_eq!(a >= 1.0, b >= 1.0, "cell {i}");
    }
}

#[test]
fn nav2_yaml_malformed() {
    let pgm = [b"P5\n2 2\n255\n".to_vec(), vec![255; 4]].concat();
    let base = yaml_with("m.pgm", "");
    let cases: Vec<(String, &str)> = vec![
        (
            base.replace("image: m.pgm\n", ""),
            "m.yaml: line 6: bad header: image: missing",
        ),
        (
            base.replace("resolution: 0.5\n", ""),
            "m.yaml: line 6: bad header: resolution: missing",
        ),
        (
            base.replace("resolution: 0.5", "resolution: fine"),
            "m.yaml: line 2: bad value \"fine\" for resolution: expected a finite number",
        ),
        (
            base.replace("resolution: 0.5", "resolution: -1"),
            "m.yaml: line 2: bad value \"-1\" for resolution: must be a positive number of metres per pixel",
        ),
        (
            base.replace("[1.0, 2.0, 0.0]", "[1.0, 2.0]"),
            "m.yaml: line 3: wrong dimensions: origin: 2 elements, expected exactly 3 (x, y, yaw)",
        ),
        (
            base.replace("[1.0, 2.0, 0.0]", "1.0"),
            "m.yaml: line 3: bad value \"1.0\" for origin: expected a list `[x, y, yaw]`",
        ),
        (
            base.replace("[1.0, 2.0, 0.0]", "[1.0, y, 0.0]"),
            "m.yaml: line 3: bad value \"y\" for origin: expected a finite number",
        ),
        (
            base.replace("negate: 0", "negate: maybe"),
            "m.yaml: line 4: bad value \"maybe\" for negate: expected 0, 1, true or false",
        ),
        (
            base.replace("free_thresh: 0.196", "free_thresh: 0.7"),
            "m.yaml: line 6: bad value \"0.7\" for free_thresh: must be below occupied_thresh 0.65",
        ),
        (
            base.replace("occupied_thresh: 0.65", "occupied_thresh: 1.5"),
            "m.yaml: line 5: bad value \"1.5\" for occupied_thresh: a threshold must be in [0, 1]",
        ),
        (
            yaml_with("m.pgm", "mode: fancy\n"),
            "m.yaml: line 7: bad value \"fancy\" for mode: expected trinary, scale or raw",
        ),
        (
            yaml_with("m.pgm", "resolution: 1\n"),
            "m.yaml: line 7: bad header: resolution: repeated (first on line 2)",
        ),
        (
            yaml_with("m.pgm", "extra:\n  - 0\n"),
            "m.yaml: line 8: bad header: - 0: indented (nested) YAML is not supported: Nav2 map files are flat `key: value` lines",
        ),
        (
            yaml_with("m.pgm", "just words\n"),
            "m.yaml: line 7: bad header: just words: expected `key: value`",
        ),
        (
            yaml_with("m.pgm", "geo_lat_deg: 45\n"),
            "m.yaml: line 8: bad header: geo_lon_deg: missing (geo_lat_deg is given)",
        ),
    ];
    for (text, want) in &cases {
        let (_, got) = msg(load_with(text, pgm.clone()));
        assert_eq!(&got, want, "input {text:?}");
    }
    // Comments and quotes are fine; unknown keys are ignored as Nav2 does, with a warning.
    let ok = format!(
        "# map\n{}\nextra_key: 3 # note\n",
        base.replace("image: m.pgm", "image: \"m.pgm\"")
    );
    let m = load_with(&ok, pgm.clone()).unwrap();
    assert_eq!(m.meta.image, "m.pgm");
    assert_eq!(
        m.meta.warnings,
        ["m.yaml: line 9: unknown key `extra_key` is ignored (Nav2 ignores it too)"]
    );
    assert_eq!(
        load_with(&base, pgm).unwrap().meta.warnings,
        Vec::<String>::new()
    );
}

#[test]
fn nav2_unknown_keys_warn_with_the_closest_known_key() {
    let pgm = [b"P5\n2 2\n255\n".to_vec(), vec![255; 4]].concat();
    let yaml = yaml_with(
        "m.pgm",
        "mdoe: scale\nnegat: 1\nMode: raw\noccupied: 0.5\norigin_x: 3\nsizes: 2\n",
    );
    let m = load_with(&yaml, pgm).unwrap();
    // The keys are still ignored, as Nav2 does: trinary, not negated.
    assert_eq!((m.meta.mode, m.meta.negate), (nav2::Mode::Trinary, false));
    assert_eq!(m.grid.values(), &[0.5; 4]);
    let hint = "is ignored (Nav2 ignores it too)";
    assert_eq!(
        m.meta.warnings,
        [
            format!("m.yaml: line 7: unknown key `mdoe` {hint}; did you mean `mode`?"),
            format!("m.yaml: line 8: unknown key `negat` {hint}; did you mean `negate`?"),
            format!("m.yaml: line 9: unknown key `Mode` {hint}; did you mean `mode`?"),
            format!(
                "m.yaml: line 10: unknown key `occupied` {hint}; did you mean `occupied_thresh`?"
            ),
            format!("m.yaml: line 11: unknown key `origin_x` {hint}; did you mean `origin`?"),
            format!("m.yaml: line 12: unknown key `sizes` {hint}"),
        ]
    );
    // A misspelled required key: the "missing" error points at the line that misspells it.
    let yaml = "image: m.pgm
resolutoin: 0.5
origin: [0, 0, 0]
occupied_thresh: 0.65
free_thresh: 0.196
";
    assert_eq!(
        nav2::parse_yaml(yaml.as_bytes(), "m.yaml")
            .unwrap_err()
            .to_string(),
        "m.yaml: line 6: bad header: resolution: missing (line 2 has `resolutoin`: a misspelling?)"
    );
    let yaml = "image: m.pgm
origin: [0, 0, 0]
sizes: 2
";
    assert_eq!(
        nav2::parse_yaml(yaml.as_bytes(), "m.yaml")
            .unwrap_err()
            .to_string(),
        "m.yaml: line 4: bad header: resolution: missing"
    );
}

#[test]
fn nav2_image_malformed() {
    let yaml = yaml_with("m.pgm", "");
    let e = nav2::parse(yaml.as_bytes(), "m.yaml", &opts(), |img| {
        Err(format!("cannot read maps/{img}: No such file or directory"))
    })
    .unwrap_err();
    assert!(matches!(e, FormatError::MissingImage { .. }));
    assert_eq!(
        e.to_string(),
        "m.yaml: line 1: image \"m.pgm\": cannot read maps/m.pgm: No such file or directory"
    );
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (
            b"P5\n2 2\n255\n\xff\xff\xff".to_vec(),
            "m.yaml: line 1: image \"m.pgm\": byte 14: truncated file: pixels: 3 bytes of pixel data, 2 x 2 x 1 = 4 needed",
        ),
        (
            b"P5\n2 2\n".to_vec(),
            "m.yaml: line 1: image \"m.pgm\": byte 7: truncated file: maxval: the PGM header ends early",
        ),
        (
            b"P5\n2 x\n255\n".to_vec(),
            "m.yaml: line 1: image \"m.pgm\": byte 5: bad header: height: expected a number, found byte 0x78",
        ),
        (
            b"P5\n0 2\n255\n".to_vec(),
            "m.yaml: line 1: image \"m.pgm\": byte 3: bad value \"0\" for width: must be at least 1",
        ),
        (
            b"P5\n2 2\n70000\n".to_vec(),
            "m.yaml: line 1: image \"m.pgm\": byte 7: bad value \"70000\" for maxval: must be in 1..=65535",
        ),
        (
            b"P2\n2 2\n100\n1 2\n3\n".to_vec(),
            "m.yaml: line 1: image \"m.pgm\": byte 17: truncated file: pixels: 3 of 2 x 2 = 4 pixels",
        ),
        (
            b"P2\n2 1\n100\n1 200\n".to_vec(),
            "m.yaml: line 1: image \"m.pgm\": byte 13: bad value \"200\" for pixel 1 (row 0, column 1): above maxval 100",
        ),
        (
            b"GIF89a".to_vec(),
            "m.yaml: line 1: image \"m.pgm\": byte 0: bad header: magic: not a PGM (P2/P5) or PNG image",
        ),
    ];
    for (img, want) in cases {
        let (_, got) = msg(load_with(&yaml, img.clone()));
        assert_eq!(got, want, "image {:?}", String::from_utf8_lossy(&img));
    }
    let mut png = encode_png(2, 2, png::ColorType::Grayscale, &[1, 2, 3, 4]);
    png.truncate(png.len() - 20);
    let at = png.len();
    let (e, s) = msg(load_with(&yaml_with("m.png", ""), png));
    assert!(matches!(e, FormatError::MissingImage { .. }), "{s}");
    assert_eq!(
        s,
        format!(
            "m.yaml: line 1: image \"m.png\": byte {at}: truncated file: PNG data: cannot decode \
             PNG: unexpected end of file"
        )
    );
}

#[test]
fn nav2_image_errors_name_the_yaml_and_the_image_line() {
    // The image key on line 3: the message leads to the YAML line, then to the image's byte.
    let yaml = "resolution: 0.5\norigin: [0, 0, 0]\nimage: pt16.pgm\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";
    let pgm = b"P5\n2 2\n65535\n\x01\x02\x03".to_vec();
    let e = nav2::parse(yaml.as_bytes(), "map.yaml", &opts(), |_| Ok(pgm.clone())).unwrap_err();
    assert_eq!(
        e,
        FormatError::MissingImage {
            file: "map.yaml".into(),
            at: Location::Line(3),
            image: "pt16.pgm".into(),
            detail: "byte 16: truncated file: pixels: 3 bytes of pixel data, 2 x 2 x 2 = 8 needed"
                .into(),
        }
    );
    assert_eq!(
        e.to_string(),
        "map.yaml: line 3: image \"pt16.pgm\": byte 16: truncated file: pixels: 3 bytes of pixel data, 2 x 2 x 2 = 8 needed"
    );
    // Decoded alone, the image is the file.
    assert_eq!(
        nav2::decode_image(&pgm, "pt16.pgm")
            .unwrap_err()
            .to_string(),
        "pt16.pgm: byte 16: truncated file: pixels: 3 bytes of pixel data, 2 x 2 x 2 = 8 needed"
    );
}

/// A PGM header's size is not trusted before the data is seen: a 23-byte file announcing
/// 46340 x 46340 pixels once reserved 4 GiB for them, which aborts a process under a memory
/// limit. This test binary runs itself again under `ulimit -v` (1 GiB) to decode them.
#[cfg(target_os = "linux")]
#[test]
fn nav2_pgm_size_is_not_reserved_before_the_data_is_seen() {
    const CHILD: &str = "RISKPLAN_PGM_RESERVE_CHILD";
    const NAME: &str = "nav2_pgm_size_is_not_reserved_before_the_data_is_seen";
    if std::env::var_os(CHILD).is_some() {
        let cases: [(&[u8], &str); 2] = [
            (
                b"P5\n46340 46340\n65535\n\0\0",
                "big.pgm: byte 23: truncated file: pixels: 2 bytes of pixel data, \
                 46340 x 46340 x 2 = 4294791200 needed",
            ),
            (
                b"P2\n46340 46340\n65535\n0 0",
                "big.pgm: byte 24: truncated file: pixels: 2 of 46340 x 46340 = 2147395600 pixels",
            ),
        ];
        for (bytes, want) in cases {
            let e = nav2::decode_image(bytes, "big.pgm").unwrap_err();
            assert_eq!(e.to_string(), want);
        }
        return;
    }
    let out = std::process::Command::new("sh")
        .arg("-c")
        .arg("ulimit -v 1048576 && exec \"$0\" --exact \"$1\" --test-threads 1")
        .arg(std::env::current_exe().unwrap())
        .arg(NAME)
        .env(CHILD, "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("1 passed"),
        "{:?}\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

// ---------------------------------------------------------------- riskplan .rpm

#[test]
fn rpm_round_trip_is_exact() {
    // Random values: raw encoding; a mostly uniform map: runs.
    let g = random_grid(31, 17, 11).with_geo(Some(GeoRef {
        lat_deg: 45.07,
        lon_deg: 7.68,
        height_m: 239.5,
    }));
    let bytes = rpm::write(&g);
    assert_eq!(bytes[60], 0, "raw encoding for random values");
    assert_eq!(rpm::parse(&bytes, "g.rpm", &opts()).unwrap(), g);

    let mut u = RiskGrid::uniform(200, 100, 5.0, 0.2).unwrap();
    u.write_rect(10, 10, 30, 20, &vec![1.0; 600]).unwrap();
    let bytes = rpm::write(&u);
    assert_eq!(bytes[60], 1, "runs for a uniform map");
    // 41 runs of 6 bytes (the block's 20 runs of 30 cells have 1-byte counts): 302 bytes
    // where raw values would take 80 076.
    assert_eq!(
        bytes.len(),
        72 + 41 * 6 + 4 - 20,
        "{} bytes for 20 000 cells",
        bytes.len()
    );
    let back = rpm::parse(&bytes, "u.rpm", &opts()).unwrap();
    assert_eq!(back, u);
    assert_eq!(back.geo(), None);
    assert_eq!(back.r_min(), u.r_min());

    // r_min option overrides the file's.
    let o = LoadOptions {
        r_min: Some(0.3),
        ..opts()
    };
    let back = rpm::parse(&bytes, "u.rpm", &o).unwrap();
    assert_eq!(back.risk(Cell::new(0, 0)), 0.3f32 as f64);
}

#[test]
fn rpm_rejects_every_truncation_and_every_flipped_byte() {
    let g = random_grid(6, 5, 5).with_geo(Some(GeoRef::new(45.0, 7.0)));
    for bytes in [
        rpm::write(&g),
        rpm::write(&RiskGrid::uniform(6, 5, 1.0, 0.4).unwrap()),
    ] {
        for n in 0..bytes.len() {
            let (e, s) = msg(rpm::parse(&bytes[..n], "t.rpm", &opts()));
            assert!(s.starts_with("t.rpm: byte "), "{s}");
            assert!(
                matches!(e, FormatError::Truncated { .. }),
                "prefix {n}: {s}"
            );
        }
        for i in 0..bytes.len() {
            for bit in [0x01u8, 0x80] {
                let mut b = bytes.clone();
                b[i] ^= bit;
                let r = rpm::parse(&b, "t.rpm", &opts());
                assert!(
                    r.is_err(),
                    "flipping bit {bit:#x} of byte {i} went unnoticed"
                );
            }
        }
    }
}

/// Re-seals a hand-edited file with a correct checksum.
fn seal(mut b: Vec<u8>) -> Vec<u8> {
    let n = b.len() - 4;
    let crc = rpm::crc32(&b[..n]);
    b[n..].copy_from_slice(&crc.to_le_bytes());
    b
}

#[test]
fn rpm_malformed_messages() {
    let g = RiskGrid::new(3, 2, 1.0, 0.01, vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6]).unwrap();
    let good = rpm::write(&g);
    assert_eq!(good[60], 0);

    let (_, s) = msg(rpm::parse(b"ncols 3\n", "t.rpm", &opts()));
    assert_eq!(
        s,
        "t.rpm: byte 0: bad header: magic: not a riskplan .rpm map (the file does not start with \\x89RPM)"
    );
    let mut v2 = good.clone();
    v2[8] = 2;
    let (_, s) = msg(rpm::parse(&seal(v2), "t.rpm", &opts()));
    assert_eq!(
        s,
        "t.rpm: byte 8: bad header: format version: version 2 is not supported (this build reads version 1)"
    );
    let mut garbled = good.clone();
    garbled[80] ^= 0x10;
    let (_, s) = msg(rpm::parse(&garbled, "t.rpm", &opts()));
    assert!(
        s.starts_with("t.rpm: byte 96: bad value")
            && s.contains("for checksum: the content's CRC-32 is"),
        "{s}"
    );
    let (_, s) = msg(rpm::parse(&good[..good.len() - 1], "t.rpm", &opts()));
    assert_eq!(
        s,
        "t.rpm: byte 99: truncated file: payload: 99 bytes, the header announces 24 bytes of payload (100 in all)"
    );
    let mut long = good.clone();
    long.push(0);
    let (_, s) = msg(rpm::parse(&long, "t.rpm", &opts()));
    assert_eq!(
        s,
        "t.rpm: byte 100: wrong dimensions: payload length: 1 bytes after the checksum the header's length leads to"
    );
    // A NaN value with a valid checksum: its byte, row and column.
    let mut nan = good.clone();
    nan[72 + 4 * 5..72 + 4 * 6].copy_from_slice(&f32::NAN.to_le_bytes());
    let (e, s) = msg(rpm::parse(&seal(nan), "t.rpm", &opts()));
    assert!(matches!(e, FormatError::BadValue { .. }));
    assert_eq!(
        s,
        "t.rpm: byte 92: bad value \"NaN\" for risk-cost at row 1, column 2: must be a number in [0, 1]"
    );
    let mut big = good.clone();
    big[72..76].copy_from_slice(&1.5f32.to_le_bytes());
    let (_, s) = msg(rpm::parse(&seal(big), "t.rpm", &opts()));
    assert_eq!(
        s,
        "t.rpm: byte 72: bad value \"1.5\" for risk-cost at row 0, column 0: must be a number in [0, 1]"
    );
    // Width that does not match the payload.
    let mut wide = good.clone();
    wide[12] = 4;
    let (_, s) = msg(rpm::parse(&seal(wide), "t.rpm", &opts()));
    assert_eq!(
        s,
        "t.rpm: byte 64: wrong dimensions: payload length: 24 bytes of raw values, 4 x 2 x 4 = 32 expected"
    );
    let mut enc = good.clone();
    enc[60] = 9;
    let (_, s) = msg(rpm::parse(&seal(enc), "t.rpm", &opts()));
    assert_eq!(
        s,
        "t.rpm: byte 60: bad header: encoding: unknown encoding 9 (0 = raw, 1 = runs)"
    );
    let mut flags = good.clone();
    flags[11] = 0x80;
    let (_, s) = msg(rpm::parse(&seal(flags), "t.rpm", &opts()));
    assert_eq!(
        s,
        "t.rpm: byte 10: bad header: flags: unknown flag bits 0x8000"
    );
    let mut lat = rpm::write(&g.clone().with_geo(Some(GeoRef::new(45.0, 7.0))));
    lat[36..44].copy_from_slice(&95.0f64.to_le_bytes());
    let (_, s) = msg(rpm::parse(&seal(lat), "t.rpm", &opts()));
    assert_eq!(
        s,
        "t.rpm: byte 36: bad value \"95\" for geo latitude: must be in [-90, 90]"
    );
    // Runs that cover too few cells.
    let u = RiskGrid::uniform(3, 2, 1.0, 0.4).unwrap();
    let mut runs = rpm::write(&u);
    assert_eq!(runs[60], 1);
    assert_eq!(runs[72], 6, "one run of 6 cells");
    runs[72] = 5;
    let (_, s) = msg(rpm::parse(&seal(runs), "t.rpm", &opts()));
    assert_eq!(
        s,
        "t.rpm: byte 77: wrong dimensions: runs: 5 cells, 3 x 2 = 6 expected"
    );
}

#[test]
fn rpm_reserved_bytes_must_be_zero() {
    let g = RiskGrid::new(3, 2, 1.0, 0.01, vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6]).unwrap();
    let good = rpm::write(&g);
    assert_eq!(&good[61..64], &[0, 0, 0]);
    for (at, v, want) in [(61, 0x01, "0x01"), (62, 0x80, "0x80"), (63, 0xff, "0xff")] {
        let mut b = good.clone();
        b[at] = v;
        let (e, s) = msg(rpm::parse(&seal(b), "t.rpm", &opts()));
        assert!(matches!(e, FormatError::BadValue { .. }), "{s}");
        assert_eq!(
            s,
            format!(
                "t.rpm: byte {at}: bad value \"{want}\" for reserved: bytes 61 to 63 must be 0 in format version 1"
            )
        );
    }
}

#[test]
fn rpm_geo_fields_without_the_geo_flag_must_be_zero() {
    let g = RiskGrid::new(3, 2, 1.0, 0.01, vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6]).unwrap();
    let good = rpm::write(&g);
    assert_eq!(good[10] & 1, 0, "no geo-reference");
    for (at, v, field) in [
        (36, 45.07, "geo latitude"),
        (44, 7.68, "geo longitude"),
        (52, -0.0, "geo height"),
    ] {
        let mut b = good.clone();
        b[at..at + 8].copy_from_slice(&f64::to_le_bytes(v));
        let s = msg(rpm::parse(&seal(b), "t.rpm", &opts())).1;
        assert_eq!(
            s,
            format!(
                "t.rpm: byte {at}: bad value \"{v}\" for {field}: must be 0 when the flags (byte 10) say the map has no geo-reference"
            )
        );
    }
}

#[test]
fn rpm_bad_cell_size_and_r_min_name_their_byte() {
    let g = RiskGrid::new(3, 2, 1.0, 0.01, vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6]).unwrap();
    let good = rpm::write(&g);
    for (v, want) in [
        (0.0, "0"),
        (-2.5, "-2.5"),
        (f64::NAN, "NaN"),
        (f64::INFINITY, "inf"),
    ] {
        let mut b = good.clone();
        b[20..28].copy_from_slice(&v.to_le_bytes());
        let (e, s) = msg(rpm::parse(&seal(b), "t.rpm", &opts()));
        assert!(matches!(e, FormatError::BadValue { .. }), "{s}");
        assert_eq!(
            s,
            format!(
                "t.rpm: byte 20: bad value \"{want}\" for cell size: must be a finite positive number of metres"
            )
        );
    }
    for (v, want) in [(1e308f64, "1e308"), (1e-300, "1e-300")] {
        let mut b = good.clone();
        b[20..28].copy_from_slice(&v.to_le_bytes());
        let s = msg(rpm::parse(&seal(b), "t.rpm", &opts())).1;
        assert_eq!(
            s,
            format!(
                "t.rpm: byte 20: bad value \"{want}\" for cell size: must lie in the supported range [0.001 m, 100000 m]"
            )
        );
    }
    for (v, want) in [
        (0.0, "0"),
        (-0.1, "-0.1"),
        (f64::NAN, "NaN"),
        (1.0, "1"),
        (2.0, "2"),
    ] {
        let mut b = good.clone();
        b[28..36].copy_from_slice(&v.to_le_bytes());
        let (e, s) = msg(rpm::parse(&seal(b.clone()), "t.rpm", &opts()));
        assert!(matches!(e, FormatError::BadValue { .. }), "{s}");
        let want = format!("t.rpm: byte 28: bad value \"{want}\" for r_min: must be in (0, 1)");
        assert_eq!(s, want);
        // The option replaces the file's r_min, but does not repair a file that is broken.
        let o = LoadOptions {
            r_min: Some(0.2),
            ..opts()
        };
        assert_eq!(msg(rpm::parse(&seal(b), "t.rpm", &o)).1, want);
    }
    // A bad option is said to be the option, not the file's r_min.
    let o = LoadOptions {
        r_min: Some(1.5),
        ..opts()
    };
    let (e, s) = msg(rpm::parse(&good, "t.rpm", &o));
    assert!(matches!(e, FormatError::BadOption { .. }), "{s}");
    assert_eq!(
        s,
        "t.rpm: invalid option r_min: 1.5 must be a number in (0, 1)"
    );
}

#[test]
fn rpm_bad_risk_is_printed_as_the_stored_f32() {
    // Raw: the value's own byte. 4 x 3 cells, row 2, column 3 is the last one.
    let g = RiskGrid::new(4, 3, 1.0, 0.01, (1..=12).map(|k| k as f32 / 20.0).collect()).unwrap();
    let mut raw = rpm::write(&g);
    assert_eq!(raw[60], 0);
    raw[72 + 4 * 11..72 + 4 * 12].copy_from_slice(&(-0.1f32).to_le_bytes());
    let (e, s) = msg(rpm::parse(&seal(raw), "t.rpm", &opts()));
    assert!(matches!(e, FormatError::BadValue { .. }), "{s}");
    assert_eq!(
        s,
        "t.rpm: byte 116: bad value \"-0.1\" for risk-cost at row 2, column 3: must be a number in [0, 1]"
    );
    // Runs: the byte of the run's value and the run's first cell. Runs of 2 and 3 cells of a
    // 5 x 1 map: the second, at payload bytes 5..10, starts at column 2.
    let mut u = RiskGrid::uniform(5, 1, 1.0, 0.4).unwrap();
    u.write_rect(2, 0, 3, 1, &[1.0; 3]).unwrap();
    let mut runs = rpm::write(&u);
    assert_eq!((runs[60], runs[72], runs[77]), (1, 2, 3));
    runs[78..82].copy_from_slice(&(-0.1f32).to_le_bytes());
    let (e, s) = msg(rpm::parse(&seal(runs), "t.rpm", &opts()));
    assert!(matches!(e, FormatError::BadValue { .. }), "{s}");
    assert_eq!(
        s,
        "t.rpm: byte 78: bad value \"-0.1\" for risk-cost at row 0, column 2: must be a number in [0, 1] (a run of 3 cells)"
    );
}

#[test]
fn rpm_cut_inside_the_magic_says_magic() {
    let (_, s) = msg(rpm::parse(&rpm::MAGIC[..5], "t.rpm", &opts()));
    assert_eq!(
        s,
        "t.rpm: byte 5: truncated file: magic: 5 bytes, the field needs bytes 0..8"
    );
    let (_, s) = msg(rpm::parse(b"", "t.rpm", &opts()));
    assert_eq!(
        s,
        "t.rpm: byte 0: truncated file: magic: 0 bytes, the field needs bytes 0..8"
    );
}
