//! `planner-service plan` run as a user runs it: the built binary on small temporary maps and
//! on the Moving AI maps, checking the JSON contract, batch mode, error messages and exports.

use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

use common::formats::{movingai, nav2, rpm};
use common::geo::{GeoRef, LatLon};
use common::path::validate_grid_path;
use common::{Cell, Point, RiskGrid};
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_planner-service");

/// A scratch directory removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new() -> Self {
        static N: AtomicUsize = AtomicUsize::new(0);
        let p = std::env::temp_dir().join(format!(
            "riskplan-plan-cli-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }
    fn file(&self, name: &str, data: impl AsRef<[u8]>) -> PathBuf {
        let p = self.0.join(name);
        std::fs::write(&p, data).unwrap();
        p
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn movingai_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/movingai")
}

fn run(args: &[&str]) -> Output {
    Command::new(BIN)
        .arg("plan")
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run planner-service")
}

fn stdout(o: &Output) -> String {
    String::from_utf8(o.stdout.clone()).unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8(o.stderr.clone()).unwrap()
}

fn ok_json(args: &[&str]) -> Value {
    let o = run(args);
    assert!(
        o.status.success(),
        "{args:?} failed: {}\n{}",
        stderr(&o),
        stdout(&o)
    );
    serde_json::from_str(&stdout(&o)).unwrap_or_else(|e| panic!("{e}: {}", stdout(&o)))
}

fn fails(args: &[&str]) -> String {
    let o = run(args);
    assert!(!o.status.success(), "{args:?} should fail: {}", stdout(&o));
    assert_eq!(o.status.code(), Some(if is_clap(&o) { 2 } else { 1 }));
    stderr(&o)
}

/// Usage errors come from clap, which exits with 2; our own errors exit with 1.
fn is_clap(o: &Output) -> bool {
    let e = stderr(o);
    e.contains("Usage:") || e.contains("try '--help'")
}

/// 10 x 5, a wall in column 4 with a gap in row 4 (the bottom row).
const WALL_MAP: &str = "type octile\nheight 5\nwidth 10\nmap\n\
    ....@.....\n\
    ....@.....\n\
    ....@.....\n\
    ....@.....\n\
    ..........\n";

fn cells_of(v: &Value) -> Vec<Cell> {
    v["cells"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| Cell::new(c[0].as_u64().unwrap() as u32, c[1].as_u64().unwrap() as u32))
        .collect()
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("field {k} missing in {v}"))
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

#[test]
fn json_contract_on_a_small_map() {
    let d = Scratch::new();
    let map = d.file("wall.map", WALL_MAP);
    let map_s = map.to_str().unwrap();
    let grid = movingai::parse_map(WALL_MAP.as_bytes(), "wall", &Default::default()).unwrap();
    let v = ok_json(&["--map", map_s, "--start", "0,0", "--goal", "9,0"]);
    assert_eq!(v["algorithm"], "riskastar");
    assert_eq!(f(&v, "k"), 0.75);
    let cells = cells_of(&v);
    assert_eq!(cells.first(), Some(&Cell::new(0, 0)));
    assert_eq!(cells.last(), Some(&Cell::new(9, 0)));
    validate_grid_path(&grid, &cells).unwrap();
    assert!(cells.contains(&Cell::new(4, 4)), "goes through the gap");
    // Waypoints are the cell centres (no post-optimization): y = 5 - row - 0.5.
    let wp = v["waypoints"].as_array().unwrap();
    assert_eq!(wp.len(), cells.len());
    assert_eq!(wp[0][0].as_f64(), Some(0.5));
    assert_eq!(wp[0][1].as_f64(), Some(4.5));
    // The reported cost and length are the Eq. 8-9 metrics of the reported cells.
    let (cost, len) = common::path::grid_path_metrics(&grid, &cells);
    assert!(close(f(&v, "cost"), cost) && close(f(&v, "length_m"), len));
    assert!(close(f(&v, "cost"), 0.5 * len), "uniform risk 0.5");
    assert!(close(f(&v, "avg_risk"), 0.5));
    // 3 diagonals and a step down to (3, 4), two steps through the gap (no corner cutting
    // past the wall's foot), 4 diagonals up to (9, 0).
    assert!(close(len, 7.0 * 2f64.sqrt() + 3.0), "length {len}");
    assert!(v["expanded"].as_u64().unwrap() > 0);
    assert!(f(&v, "solve_ms") >= 0.0);
    assert_eq!(v["post_optimized"], false);
    assert!(v.get("trajectory").is_none());

    // Post-optimization: fewer waypoints, never more cost, same endpoints.
    let p = ok_json(&[
        "--map",
        map_s,
        "--start",
        "0,0",
        "--goal",
        "9,0",
        "--post-opt",
    ]);
    assert_eq!(p["post_optimized"], true);
    let pw = p["waypoints"].as_array().unwrap();
    assert!(pw.len() < wp.len() && pw.len() >= 3, "{pw:?}");
    assert_eq!(pw.first(), wp.first());
    assert_eq!(pw.last(), wp.last());
    assert!(f(&p, "cost") <= f(&v, "cost") + 1e-9);
    assert!(f(&p, "length_m") < f(&v, "length_m"));
    assert!(close(f(&p["grid_path"], "cost"), f(&v, "cost")));
    let pts: Vec<Point> = pw
        .iter()
        .map(|q| Point::new(q[0].as_f64().unwrap(), q[1].as_f64().unwrap()))
        .collect();
    let poly = common::Polyline::new(&grid, pts).unwrap();
    assert!(poly.is_clear(&grid));
    assert!(close(poly.cost, f(&p, "cost")));

    // Options reach the planner and the loader.
    let a = ok_json(&[
        "--map",
        map_s,
        "--start",
        "0,0",
        "--goal",
        "9,0",
        "--algorithm",
        "astar",
        "--uniform-risk",
        "0.2",
        "--cell-size-m",
        "5",
    ]);
    assert_eq!(a["algorithm"], "astar");
    assert_eq!(f(&a, "k"), 1.0);
    assert!(close(f(&a, "length_m"), 5.0 * len));
    assert!(close(f(&a, "avg_risk"), 0.2f32 as f64));
    let r = ok_json(&[
        "--map",
        map_s,
        "--start",
        "0,0",
        "--goal",
        "9,0",
        "--algorithm",
        "rastar",
        "--ra-weight",
        "2",
        "--k",
        "0",
    ]);
    assert_eq!(r["algorithm"], "rastar");
    assert_eq!(f(&r, "ra_weight"), 2.0);
    assert_eq!(f(&r, "k"), 0.0);

    // --out writes the same document to a file.
    let out = d.0.join("out.json");
    let o = run(&[
        "--map",
        map_s,
        "--start",
        "0,0",
        "--goal",
        "9,0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success() && o.stdout.is_empty());
    let w: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(w["cells"], v["cells"]);
}

#[test]
fn errors_name_the_problem() {
    let d = Scratch::new();
    let map = d.file("wall.map", WALL_MAP);
    let m = map.to_str().unwrap();
    let e = fails(&["--map", m, "--start", "50,1", "--goal", "9,0"]);
    assert!(
        e.contains("start cell (50, 1) is outside the 10 x 5 map"),
        "{e}"
    );
    let e = fails(&["--map", m, "--start", "0,0", "--goal", "-1,0"]);
    assert!(
        e.contains("goal cell (-1, 0) is outside the 10 x 5 map"),
        "{e}"
    );
    let e = fails(&["--map", m, "--start", "4,0", "--goal", "9,0"]);
    assert!(e.contains("start cell (4, 0) is a no-fly cell"), "{e}");
    let e = fails(&["--map", m, "--start", "0,0", "--goal", "4,2"]);
    assert!(e.contains("goal cell (4, 2) is a no-fly cell"), "{e}");
    let walled = d.file(
        "walled.map",
        "type octile\nheight 3\nwidth 3\nmap\n.@.\n.@.\n.@.\n",
    );
    let e = fails(&[
        "--map",
        walled.to_str().unwrap(),
        "--start",
        "0,0",
        "--goal",
        "2,2",
    ]);
    assert!(e.contains("no path from (0, 0) to (2, 2)"), "{e}");
    let e = fails(&[
        "--map",
        m,
        "--start",
        "0,0",
        "--goal",
        "9,0",
        "--max-expansions",
        "3",
    ]);
    assert!(e.contains("budget of 3 expansions exhausted"), "{e}");

    // Bad arguments.
    let e = fails(&["--map", m, "--start", "3", "--goal", "9,0"]);
    assert!(
        e.contains("expected a cell as X,Y (column,row), got \"3\""),
        "{e}"
    );
    let e = fails(&["--map", m, "--start", "0,0", "--goal", "9,0", "--k", "-1"]);
    assert!(e.contains("k must be >= 0"), "{e}");
    let e = fails(&[
        "--map",
        m,
        "--start",
        "0,0",
        "--goal",
        "9,0",
        "--algorithm",
        "bfs",
    ]);
    assert!(e.contains("unknown algorithm \"bfs\""), "{e}");
    let e = fails(&[
        "--map",
        m,
        "--start",
        "0,0",
        "--goal",
        "9,0",
        "--uniform-risk",
        "1",
    ]);
    assert!(e.contains("must be in (0, 1)"), "{e}");
    let e = fails(&["--map", m, "--start", "0,0", "--goal", "9,0", "--smooth"]);
    assert!(e.contains("--turn-radius-m"), "{e}");
    let e = fails(&["--map", m, "--start", "0,0"]);
    assert!(e.contains("--goal"), "{e}");
    let e = fails(&["--map", m, "--goal", "0,0"]);
    assert!(e.contains("--start"), "{e}");

    // Map problems.
    let e = fails(&[
        "--map",
        "/nonexistent/x.map",
        "--start",
        "0,0",
        "--goal",
        "1,1",
    ]);
    assert!(e.contains("cannot read map file /nonexistent/x.map"), "{e}");
    let tif = d.file("x.tif", "II*");
    let e = fails(&[
        "--map",
        tif.to_str().unwrap(),
        "--start",
        "0,0",
        "--goal",
        "1,1",
    ]);
    assert!(e.contains("unknown map format \"tif\""), "{e}");
    let short = d.file("short.map", "type octile\nheight 3\nwidth 2\nmap\n..\n..\n");
    let e = fails(&[
        "--map",
        short.to_str().unwrap(),
        "--start",
        "0,0",
        "--goal",
        "1,1",
    ]);
    assert!(
        e.contains("short.map: line 7: truncated file: height: 2 rows, the header says height 3"),
        "{e}"
    );
    // Exports that need a geo-reference say so.
    let e = fails(&[
        "--map", m, "--start", "0,0", "--goal", "9,0", "--format", "geojson",
    ]);
    assert!(
        e.contains("GeoJSON export needs a geo-referenced map"),
        "{e}"
    );
    let e = fails(&[
        "--map", m, "--start", "0,0", "--goal", "9,0", "--format", "qgc-plan",
    ]);
    assert!(
        e.contains("QGroundControl plan export needs a geo-referenced map"),
        "{e}"
    );
}

#[test]
fn batch_prints_one_line_per_query_and_exits_2_on_failures() {
    let d = Scratch::new();
    let map = d.file("wall.map", WALL_MAP);
    let q = d.file(
        "q.csv",
        "# sx,sy,gx,gy\n0,0,9,0\n\n4,0,9,0   # start in the wall\n1,1,2,2\n1,2,3\n0,0,99,0\r\n9,4,0,4\n",
    );
    let o = run(&[
        "--map",
        map.to_str().unwrap(),
        "--queries",
        q.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let lines: Vec<Value> = stdout(&o)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 6);
    assert_eq!(lines[0]["start"], serde_json::json!([0, 0]));
    assert_eq!(lines[0]["goal"], serde_json::json!([9, 0]));
    let err = |i: usize| lines[i]["error"].as_str().unwrap_or_default().to_string();
    assert_eq!(err(1), "start cell (4, 0) is a no-fly cell");
    assert_eq!(lines[1].as_object().unwrap().len(), 1, "only the error");
    assert!(close(f(&lines[2], "length_m"), 2f64.sqrt()));
    assert!(
        err(3).contains("q.csv: line 6: expected sx,sy,gx,gy"),
        "{}",
        err(3)
    );
    assert_eq!(err(4), "goal cell (99, 0) is outside the 10 x 5 map");
    assert_eq!(lines[5]["cells"].as_array().unwrap().len(), 10);
    assert!(
        stderr(&o).contains("3 of 6 queries failed"),
        "{}",
        stderr(&o)
    );

    // All good: exit 0.
    let q = d.file("ok.csv", "0,0,9,0\n9,4,0,4\n");
    let o = run(&[
        "--map",
        map.to_str().unwrap(),
        "--queries",
        q.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(stdout(&o).lines().count(), 2);
    let e = fails(&[
        "--map",
        map.to_str().unwrap(),
        "--queries",
        q.to_str().unwrap(),
        "--format",
        "svg",
    ]);
    assert!(
        e.contains("--queries prints one JSON line per query: use --format json"),
        "{e}"
    );
    let e = fails(&[
        "--map",
        map.to_str().unwrap(),
        "--queries",
        "/nonexistent/q.csv",
    ]);
    assert!(
        e.contains("cannot read queries file /nonexistent/q.csv"),
        "{e}"
    );
    // --start with --queries is a usage error.
    let e = fails(&[
        "--map",
        map.to_str().unwrap(),
        "--queries",
        q.to_str().unwrap(),
        "--start",
        "0,0",
    ]);
    assert!(e.contains("cannot be used with"), "{e}");
}

/// The Moving AI maps through the whole command, in batch: A* and riskA* (k = 1) lengths
/// match the `.scen` optimum on a sample of each file's problems.
#[test]
fn movingai_maps_through_the_cli() {
    let d = Scratch::new();
    for name in ["arena.map", "den312d.map", "Paris_1_256.map"] {
        let dir = movingai_dir();
        let scen = movingai::parse_scen(
            &std::fs::read(dir.join(format!("{name}.scen"))).unwrap(),
            name,
        )
        .unwrap();
        // Every 10th problem: all buckets, short and long.
        let sample: Vec<_> = scen.iter().step_by(10).collect();
        let csv: String = sample
            .iter()
            .map(|s| format!("{},{},{},{}\n", s.start.x, s.start.y, s.goal.x, s.goal.y))
            .collect();
        let q = d.file(&format!("{name}.csv"), csv);
        let map = dir.join(name);
        // riskA* also guided by landmark bounds: the same optimal lengths.
        for (alg, k, scale, extra) in [
            ("astar", "1", 1.0, &[][..]),
            ("riskastar", "1", 0.5, &[][..]),
            ("riskastar", "1", 0.5, &["--landmarks", "8"][..]),
        ] {
            let mut args = vec![
                "--map",
                map.to_str().unwrap(),
                "--queries",
                q.to_str().unwrap(),
                "--algorithm",
                alg,
                "--k",
                k,
            ];
            args.extend_from_slice(extra);
            let o = run(&args);
            assert_eq!(o.status.code(), Some(0), "{name} {alg}: {}", stderr(&o));
            let out = stdout(&o);
            let lines: Vec<&str> = out.lines().collect();
            assert_eq!(lines.len(), sample.len());
            for (s, l) in sample.iter().zip(lines) {
                let v: Value = serde_json::from_str(l).unwrap();
                let want = s.optimal_length;
                let tol = s.printed_unit() + 1e-7 * want;
                let got = if alg == "astar" {
                    f(&v, "length_m")
                } else {
                    f(&v, "cost") / scale
                };
                assert!(
                    (got - want).abs() <= tol,
                    "{name} line {} {alg} {extra:?}: {got} vs {want}",
                    s.line
                );
                if !extra.is_empty() {
                    assert_eq!(v["landmarks"], 8, "{v}");
                }
            }
        }
    }
}

/// `--landmarks N`: the same paths' costs as Eq. 11 alone (k = 1 and the paper's 0.75), no
/// more expansions, the count and build time reported; bad counts and other planners refused.
#[test]
fn landmarks_guide_riskastar_to_the_same_costs() {
    let d = Scratch::new();
    let map = movingai_dir().join("den312d.map");
    // Three long problems of the .scen file.
    let q = d.file("q.csv", "9,77,61,41\n61,69,10,19\n61,74,7,6\n");
    for k in ["1", "0.75"] {
        let base = [
            "--map",
            map.to_str().unwrap(),
            "--queries",
            q.to_str().unwrap(),
            "--k",
            k,
        ];
        let plain = run(&base);
        let mut with = base.to_vec();
        with.extend_from_slice(&["--landmarks", "4"]);
        let guided = run(&with);
        assert_eq!(plain.status.code(), Some(0), "{}", stderr(&plain));
        assert_eq!(guided.status.code(), Some(0), "{}", stderr(&guided));
        let (a, b) = (stdout(&plain), stdout(&guided));
        let (a, b): (Vec<&str>, Vec<&str>) = (a.lines().collect(), b.lines().collect());
        assert_eq!(a.len(), 3);
        assert_eq!(b.len(), 3);
        let mut fewer = false;
        for (x, y) in a.iter().zip(&b) {
            let (x, y): (Value, Value) = (
                serde_json::from_str(x).unwrap(),
                serde_json::from_str(y).unwrap(),
            );
            assert!(close(f(&x, "cost"), f(&y, "cost")), "k {k}: {x} vs {y}");
            assert!(x.get("landmarks").is_none());
            assert_eq!(y["landmarks"], 4);
            assert!(f(&y, "landmarks_build_ms") >= 0.0);
            assert!(f(&y, "expanded") <= f(&x, "expanded"), "k {k}: {y} vs {x}");
            fewer |= f(&y, "expanded") < f(&x, "expanded");
        }
        assert!(fewer, "k {k}: the landmarks saved no expansion");
    }
    let m = map.to_str().unwrap();
    let e = fails(&[
        "--map",
        m,
        "--start",
        "9,77",
        "--goal",
        "61,41",
        "--landmarks",
        "0",
    ]);
    assert!(
        e.contains("expected a landmark count from 1 to 64, got \"0\""),
        "{e}"
    );
    let e = fails(&[
        "--map",
        m,
        "--start",
        "9,77",
        "--goal",
        "61,41",
        "--landmarks",
        "65",
    ]);
    assert!(e.contains("from 1 to 64"), "{e}");
    let e = fails(&[
        "--map",
        m,
        "--start",
        "9,77",
        "--goal",
        "61,41",
        "--landmarks",
        "4",
        "--algorithm",
        "astar",
    ]);
    assert!(e.contains("--landmarks guides riskastar only"), "{e}");
}

fn geo_grid() -> RiskGrid {
    let mut g = RiskGrid::uniform(40, 30, 5.0, 0.3).unwrap();
    g.write_rect(15, 5, 5, 20, &[1.0; 100]).unwrap();
    g.write_rect(5, 5, 5, 5, &[0.8; 25]).unwrap();
    g.with_geo(Some(GeoRef {
        lat_deg: 45.07,
        lon_deg: 7.68,
        height_m: 240.0,
    }))
}

#[test]
fn exports_parse_with_the_expected_structure() {
    let d = Scratch::new();
    let grid = geo_grid();
    let map = d.file("city.rpm", rpm::write(&grid));
    let m = map.to_str().unwrap();
    let base = [
        "--map",
        m,
        "--start",
        "2,27",
        "--goal",
        "37,2",
        "--post-opt",
    ];
    let with = |extra: &[&str]| -> Vec<String> {
        base.iter().chain(extra).map(|s| s.to_string()).collect()
    };
    let args =
        |v: &Vec<String>| -> Output { run(&v.iter().map(String::as_str).collect::<Vec<_>>()) };
    let j = ok_json(&base);
    let wp: Vec<Point> = j["waypoints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|q| Point::new(q[0].as_f64().unwrap(), q[1].as_f64().unwrap()))
        .collect();

    // GeoJSON: a Feature with a [lon, lat] LineString of the final waypoints.
    let o = args(&with(&["--format", "geojson"]));
    assert!(o.status.success(), "{}", stderr(&o));
    let g: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(g["type"], "Feature");
    assert_eq!(g["geometry"]["type"], "LineString");
    let coords = g["geometry"]["coordinates"].as_array().unwrap();
    assert_eq!(coords.len(), wp.len());
    let geo = grid.geo().unwrap();
    for (c, p) in coords.iter().zip(&wp) {
        let (lon, lat) = (c[0].as_f64().unwrap(), c[1].as_f64().unwrap());
        assert!(
            (lon - 7.68).abs() < 0.01 && (lat - 45.07).abs() < 0.01,
            "{c}"
        );
        let back = geo.to_local(LatLon {
            lat_deg: lat,
            lon_deg: lon,
        });
        assert!(back.dist(*p) < 1e-3, "{back:?} vs {p:?}");
    }
    assert!(close(f(&g["properties"], "cost"), f(&j, "cost")));

    // QGroundControl: takeoff, waypoints, land, [lat, lon] order.
    let o = args(&with(&["--format", "qgc-plan", "--altitude-m", "60"]));
    assert!(o.status.success(), "{}", stderr(&o));
    let p: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(p["fileType"], "Plan");
    assert_eq!(p["groundStation"], "QGroundControl");
    let items = p["mission"]["items"].as_array().unwrap();
    assert_eq!(items.len(), wp.len() + 1);
    assert_eq!(items[0]["command"], 22);
    assert!(items[1..items.len() - 1].iter().all(|i| i["command"] == 16));
    assert_eq!(items[items.len() - 1]["command"], 21);
    assert_eq!(items[1]["params"][6].as_f64(), Some(60.0));
    let home = &p["mission"]["plannedHomePosition"];
    assert!((home[0].as_f64().unwrap() - 45.07).abs() < 0.01);
    assert!((home[1].as_f64().unwrap() - 7.68).abs() < 0.01);
    assert_eq!(p["geoFence"]["version"], 2);

    // SVG: the map and both paths.
    let out = d.0.join("city.svg");
    let o = args(&with(&["--format", "svg", "--out", out.to_str().unwrap()]));
    assert!(o.status.success(), "{}", stderr(&o));
    let svg = std::fs::read_to_string(&out).unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..40]);
    assert!(svg.contains(r#"id="grid-path""#) && svg.contains(r#"id="post-optimized""#));
    assert!(
        svg.contains(r##"fill="#000000""##),
        "no-fly cells are black"
    );
    assert!(svg.trim_end().ends_with("</svg>"));

    // --geo-origin geo-references a plain map.
    let plain = d.file("plain.map", WALL_MAP);
    let g = ok_json(&[
        "--map",
        plain.to_str().unwrap(),
        "--start",
        "0,0",
        "--goal",
        "9,0",
        "--format",
        "geojson",
        "--geo-origin",
        "48.1,-1.5",
    ]);
    let c0 = &g["geometry"]["coordinates"][0];
    assert!((c0[0].as_f64().unwrap() + 1.5).abs() < 0.001, "{c0}");
    assert!((c0[1].as_f64().unwrap() - 48.1).abs() < 0.001, "{c0}");
}

#[test]
fn smoothing_adds_a_trajectory_or_reports_why_not() {
    let d = Scratch::new();
    let grid = geo_grid();
    let map = d.file("city.rpm", rpm::write(&grid));
    let m = map.to_str().unwrap();
    let args = [
        "--map",
        m,
        "--start",
        "2,27",
        "--goal",
        "37,2",
        "--post-opt",
        "--smooth",
        "--turn-radius-m",
        "8",
    ];
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    let t = &v["trajectory"];
    let segs = t["segments"].as_array().unwrap();
    assert!(!segs.is_empty());
    for s in segs {
        let word = s["word"].as_str().unwrap();
        assert!(
            ["LSL", "LSR", "RSL", "RSR", "RLR", "LRL"].contains(&word),
            "{word}"
        );
        assert_eq!(s["lengths_m"].as_array().unwrap().len(), 3);
    }
    let total: f64 = segs
        .iter()
        .flat_map(|s| s["lengths_m"].as_array().unwrap().clone())
        .map(|x| x.as_f64().unwrap())
        .sum();
    assert!(
        close(f(t, "length_m"), total),
        "{total} vs {}",
        f(t, "length_m")
    );
    // A curve through the waypoints is no shorter than the polyline.
    assert!(f(t, "length_m") >= f(&v, "length_m") - 1e-6);
    assert!(f(&v, "smooth_ms") >= 0.0);
    let mut svg_args: Vec<&str> = args.to_vec();
    svg_args.extend(["--format", "svg"]);
    let o = run(&svg_args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains(r#"id="smoothed""#));

    // A radius that cannot fit the gap, with no room to fall back: a clean error, no output.
    let wall = d.file("wall.map", WALL_MAP);
    let o = run(&[
        "--map",
        wall.to_str().unwrap(),
        "--start",
        "0,0",
        "--goal",
        "9,0",
        "--post-opt",
        "--smooth",
        "--turn-radius-m",
        "50",
        "--min-turn-radius-m",
        "50",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(o.stdout.is_empty());
    let e = stderr(&o);
    assert!(
        e.contains("error: smoothing failed: no safe curve between waypoints"),
        "{e}"
    );
    let e = fails(&[
        "--map",
        wall.to_str().unwrap(),
        "--start",
        "0,0",
        "--goal",
        "9,0",
        "--smooth",
        "--turn-radius-m",
        "2",
        "--min-turn-radius-m",
        "3",
    ]);
    assert!(
        e.contains("--min-turn-radius-m 3 is larger than --turn-radius-m 2"),
        "{e}"
    );
    // A radius far below a cell (1 m here) is refused before planning: such radii made the
    // smoother run for minutes.
    for (flags, want) in [
        (
            ["--turn-radius-m", "1e-9", "--min-turn-radius-m", "1e-9"],
            "--turn-radius-m = 1e-9 m is below 0.05 m",
        ),
        (
            ["--turn-radius-m", "0.1", "--min-turn-radius-m", "0.01"],
            "--min-turn-radius-m (default R / 4) = 0.01 m is below 0.05 m",
        ),
    ] {
        let mut a = vec![
            "--map",
            wall.to_str().unwrap(),
            "--start",
            "0,0",
            "--goal",
            "9,0",
            "--smooth",
        ];
        a.extend(flags);
        let e = fails(&a);
        assert!(e.contains(want), "{e}");
    }
}

#[test]
fn every_map_format_plans() {
    let d = Scratch::new();
    let grid = geo_grid();
    let rpm_p = d.file("g.rpm", rpm::write(&grid));
    let asc_p = d.file("g.asc", common::formats::asc::write(&grid, 0.0, 0.0));
    let files = nav2::write(&grid, "g.pgm", nav2::WriteMode::Scale);
    let yaml_p = d.file("g.yaml", &files.yaml);
    d.file("g.pgm", &files.pgm);
    let mut costs = Vec::new();
    for p in [&rpm_p, &asc_p, &yaml_p] {
        let v = ok_json(&[
            "--map",
            p.to_str().unwrap(),
            "--start",
            "2,27",
            "--goal",
            "37,2",
        ]);
        costs.push(f(&v, "cost"));
        let cells = cells_of(&v);
        validate_grid_path(&grid, &cells).unwrap();
    }
    // .rpm and .asc are exact; the 8-bit Nav2 image is within a grey level of risk.
    assert!(close(costs[0], costs[1]), "{costs:?}");
    let len = 200.0;
    assert!((costs[0] - costs[2]).abs() <= len / 255.0, "{costs:?}");
    // A missing Nav2 image is named.
    std::fs::remove_file(d.0.join("g.pgm")).unwrap();
    let e = fails(&[
        "--map",
        yaml_p.to_str().unwrap(),
        "--start",
        "2,27",
        "--goal",
        "37,2",
    ]);
    assert!(
        e.contains("g.yaml: line 1: image \"g.pgm\": cannot read"),
        "{e}"
    );
}

/// Offline post-optimization keeps the flight clearance the service's paths keep (1 m, at
/// most a quarter cell) unless told otherwise; `--clearance-m 0` is the paper's Alg. 2, whose
/// shortcut here passes a no-fly corner closer than that.
#[test]
fn post_optimized_shortcuts_keep_the_flight_clearance_by_default() {
    let s = Scratch::new();
    let text = "type octile\nheight 3\nwidth 5\nmap\n...@.\n..@..\n.....\n";
    let map = s.file("diag.map", text);
    let map_s = map.to_str().unwrap();
    let grid = movingai::parse_map(text.as_bytes(), "diag.map", &Default::default()).unwrap();
    let points = |v: &Value| -> Vec<Point> {
        v["waypoints"]
            .as_array()
            .unwrap()
            .iter()
            .map(|q| Point::new(q[0].as_f64().unwrap(), q[1].as_f64().unwrap()))
            .collect()
    };
    let keeps = |pts: &[Point], c: f64| {
        pts.windows(2)
            .all(|w| common::los::segment_keeps_clearance(&grid, w[0], w[1], c))
    };
    let args = [
        "--map",
        map_s,
        "--start",
        "4,0",
        "--goal",
        "0,0",
        "--post-opt",
    ];
    let safe = ok_json(&args);
    assert_eq!(safe["clearance_m"], 0.25);
    assert!(keeps(&points(&safe), 0.25), "{:?}", points(&safe));
    let paper = ok_json(&[&args[..], &["--clearance-m", "0"]].concat());
    assert_eq!(paper["clearance_m"], 0.0);
    assert!(!keeps(&points(&paper), 0.25), "{:?}", points(&paper));
    assert!(
        common::Polyline::new(&grid, points(&paper))
            .unwrap()
            .is_clear(&grid)
    );
    // The room costs something here, never more than the grid path.
    assert!(paper["cost"].as_f64().unwrap() < safe["cost"].as_f64().unwrap());
    assert!(safe["cost"].as_f64().unwrap() <= safe["grid_path"]["cost"].as_f64().unwrap() + 1e-9);
    let e = fails(
        &[
            &args[..],
            &["--smooth", "--turn-radius-m", "2", "--clearance-m", "0.5"],
        ]
        .concat(),
    );
    assert!(
        e.contains("--clearance-m 0.5 must be below the smallest turn radius"),
        "{e}"
    );
}

/// Options that a run does not use are named in a warning, not dropped silently; a
/// directory is not a map.
#[test]
fn unused_options_are_warned_about_and_a_directory_is_not_a_map() {
    let s = Scratch::new();
    let map = s.file("m.map", "type octile\nheight 1\nwidth 3\nmap\n...\n");
    let map_s = map.to_str().unwrap();
    let o = run(&[
        "--map",
        map_s,
        "--start",
        "0,0",
        "--goal",
        "2,0",
        "--ra-weight",
        "5",
        "--los-cost",
        "sampled",
        "--min-turn-radius-m",
        "1",
        "--clearance-m",
        "0.1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    for w in [
        "--ra-weight has no effect on riskastar",
        "--los-cost has no effect without --post-opt",
        "--min-turn-radius-m has no effect without --smooth",
        "--clearance-m has no effect without --post-opt or --smooth",
    ] {
        assert!(e.contains(w), "missing {w:?} in {e}");
    }
    // A map with its own risk-costs takes no uniform risk.
    let g = RiskGrid::new(3, 1, 1.0, 0.01, vec![0.2, 0.3, 0.4]).unwrap();
    let asc_map = s.file("m.asc", common::formats::asc::write(&g, 0.0, 0.0));
    let o = run(&[
        "--map",
        asc_map.to_str().unwrap(),
        "--start",
        "0,0",
        "--goal",
        "2,0",
        "--uniform-risk",
        "0.3",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--uniform-risk is ignored"),
        "{}",
        stderr(&o)
    );
    let dir = s.0.to_str().unwrap();
    let e = fails(&["--map", dir, "--start", "0,0", "--goal", "2,0"]);
    assert!(
        e.contains(&format!("{dir}: is a directory, not a map file")),
        "{e}"
    );
}

/// A misspelled key of a Nav2 YAML is not an error (Nav2 ignores unknown keys too) but the
/// run says so, with the key it probably meant.
#[test]
fn a_misspelled_nav2_key_is_named_in_a_warning() {
    let s = Scratch::new();
    let grid = RiskGrid::new(3, 1, 0.5, 0.01, vec![0.2, 0.3, 0.4]).unwrap();
    let files = nav2::write(&grid, "m.pgm", nav2::WriteMode::Scale);
    let yaml = files.yaml.clone() + "negat: 1\n";
    let y = s.file("m.yaml", yaml);
    s.file("m.pgm", &files.pgm);
    let o = run(&[
        "--map",
        y.to_str().unwrap(),
        "--start",
        "0,0",
        "--goal",
        "2,0",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("unknown key `negat` is ignored (Nav2 ignores it too); did you mean `negate`?"),
        "{e}"
    );
}
