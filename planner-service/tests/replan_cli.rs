//! CLI tests of `planner-service replan` and `replan-bench`.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

const W: usize = 30;
const H: usize = 20;

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("riskplan-replan-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Writes an ESRI ASCII grid of 5 m cells; `f(x, y)` gives the risk (1 = no-fly).
fn write_asc(path: &Path, f: impl Fn(usize, usize) -> f64) {
    let mut s =
        format!("ncols {W}\nnrows {H}\nxllcorner 0\nyllcorner 0\ncellsize 5\nNODATA_value -9999\n");
    for y in 0..H {
        let row: Vec<String> = (0..W).map(|x| format!("{}", f(x, y))).collect();
        s.push_str(&row.join(" "));
        s.push('\n');
    }
    std::fs::write(path, s).unwrap();
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_planner-service"))
}

fn run(args: &[&str]) -> (i32, Value, String) {
    let out = bin().args(args).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    let v = serde_json::from_str(&stdout).unwrap_or(Value::Null);
    (out.status.code().unwrap_or(-1), v, stderr)
}

fn blob(x: usize, y: usize) -> bool {
    (13..=17).contains(&x) && (8..=12).contains(&y)
}

#[test]
fn replan_with_new_map_goes_round_the_blob() {
    let d = dir("newmap");
    let (old, new) = (d.join("old.asc"), d.join("new.asc"));
    write_asc(&old, |_, _| 0.1);
    write_asc(&new, |x, y| if blob(x, y) { 0.9 } else { 0.1 });
    let (code, v, err) = run(&[
        "replan",
        "--map",
        old.to_str().unwrap(),
        "--new-map",
        new.to_str().unwrap(),
        "--start",
        "2,10",
        "--goal",
        "27,10",
        "--position",
        "5,10",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["outcome"], "repaired");
    assert_eq!(v["algorithm"], "borderland");
    let cost = v["cost"].as_f64().unwrap();
    let old_cost = v["old_cost_on_new_map"].as_f64().unwrap();
    assert!(cost < old_cost, "{cost} vs {old_cost}");
    assert!(v["length_m"].as_f64().unwrap() > 100.0);
    assert!(v["solve_ms"].as_f64().unwrap() >= 0.0);
    assert_eq!(v["segments_found"], 1);
    assert_eq!(v["repaired"], 1);
    assert_eq!(v["stretches"][0]["branch"]["branch"], "circumnavigate");
    let cells = v["cells"].as_array().unwrap();
    // It may graze the blob's rim (touched cells count corners), never cross its inside.
    let inner = |x: usize, y: usize| (14..=16).contains(&x) && (9..=11).contains(&y);
    assert!(cells.iter().all(|c| !inner(
        c[0].as_u64().unwrap() as usize,
        c[1].as_u64().unwrap() as usize
    )));
    assert!(blob(15, 10));
    assert_eq!(cells[0], serde_json::json!([5, 10]));
    let wp = v["waypoints"].as_array().unwrap();
    assert_eq!(wp[0], v["position"]["point"]);
    assert_eq!(cells.last().unwrap(), &serde_json::json!([27, 10]));
}

#[test]
fn replan_with_delta_every_algorithm() {
    let d = dir("delta");
    let old = d.join("old.asc");
    write_asc(&old, |_, _| 0.2);
    // A no-fly rectangle across the path, as a delta.
    let values = vec![1.0; 2 * 9];
    let delta = serde_json::json!({"epoch": 0, "base_version": 4, "version": 5,
        "patches": [{"x0": 14, "y0": 6, "width": 2, "height": 9, "values": values}]});
    let df = d.join("delta.json");
    std::fs::write(&df, delta.to_string()).unwrap();
    let mut costs = Vec::new();
    for alg in ["borderland", "dstarlite", "riskastar"] {
        let (code, v, err) = run(&[
            "replan",
            "--map",
            old.to_str().unwrap(),
            "--delta",
            df.to_str().unwrap(),
            "--map-version",
            "4",
            "--start",
            "2,10",
            "--goal",
            "27,10",
            "--position",
            "8,10",
            "--algorithm",
            alg,
        ]);
        assert_eq!(code, 0, "{alg}: {err}");
        assert_eq!(v["old_path_valid"], false, "{alg}");
        assert_ne!(v["outcome"], "unchanged", "{alg}");
        for c in v["cells"].as_array().unwrap() {
            let (x, y) = (c[0].as_u64().unwrap(), c[1].as_u64().unwrap());
            assert!(
                !((14..=15).contains(&x) && (6..=14).contains(&y)),
                "{alg} enters no-fly at {x},{y}"
            );
        }
        costs.push(v["cost"].as_f64().unwrap());
    }
    // D* Lite and riskA* are optimal on the grid; post-optimization of two equal-cost grid
    // paths may differ a little.
    assert!((costs[1] - costs[2]).abs() < 0.01 * costs[2], "{costs:?}");
    assert!(
        costs[0] >= costs[2] * 0.99 && costs[0] <= costs[2] * 1.1,
        "{costs:?}"
    );
}

#[test]
fn replan_rejects_bad_input_clearly() {
    let d = dir("bad");
    let old = d.join("old.asc");
    write_asc(&old, |_, _| 0.2);
    let o = old.to_str().unwrap();
    // Position off the path.
    let df = d.join("ok.json");
    std::fs::write(
        &df,
        r#"{"epoch":0,"base_version":0,"version":1,"patches":[]}"#,
    )
    .unwrap();
    let (code, _, err) = run(&[
        "replan",
        "--map",
        o,
        "--delta",
        df.to_str().unwrap(),
        "--start",
        "2,10",
        "--goal",
        "27,10",
        "--position",
        "5,2",
    ]);
    assert_eq!(code, 1);
    assert!(
        err.contains("--position 5,2 is not a cell of the old path"),
        "{err}"
    );
    // A gap between the map's version and the delta's base.
    let gap = d.join("gap.json");
    std::fs::write(
        &gap,
        r#"{"epoch":0,"base_version":3,"version":4,"patches":[]}"#,
    )
    .unwrap();
    let (code, _, err) = run(&[
        "replan",
        "--map",
        o,
        "--delta",
        gap.to_str().unwrap(),
        "--start",
        "2,10",
        "--goal",
        "27,10",
        "--position",
        "5,10",
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("version gap"), "{err}");
    // Malformed delta: file, line and column named.
    let bad = d.join("bad.json");
    std::fs::write(&bad, "{\"epoch\": 0,\n \"base_version\": \"zero\"}").unwrap();
    let (code, _, err) = run(&[
        "replan",
        "--map",
        o,
        "--delta",
        bad.to_str().unwrap(),
        "--start",
        "2,10",
        "--goal",
        "27,10",
        "--position",
        "5,10",
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("bad.json: line 2, column"), "{err}");
    // Outside the map.
    let (code, _, err) = run(&[
        "replan",
        "--map",
        o,
        "--delta",
        df.to_str().unwrap(),
        "--start",
        "2,10",
        "--goal",
        "40,10",
        "--position",
        "5,10",
    ]);
    assert_eq!(code, 1);
    assert!(
        err.contains("--goal 40,10 is outside the 30 x 20 map"),
        "{err}"
    );
}

#[test]
fn replan_reports_no_solution_with_exit_code_2() {
    let d = dir("nosol");
    let (old, new) = (d.join("old.asc"), d.join("new.asc"));
    write_asc(&old, |_, _| 0.1);
    write_asc(&new, |x, y| {
        let ring = x.abs_diff(27) <= 1 && y.abs_diff(10) <= 1 && !(x == 27 && y == 10);
        if ring { 1.0 } else { 0.1 }
    });
    let (code, v, err) = run(&[
        "replan",
        "--map",
        old.to_str().unwrap(),
        "--new-map",
        new.to_str().unwrap(),
        "--start",
        "2,10",
        "--goal",
        "27,10",
        "--position",
        "5,10",
    ]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(v["outcome"], "no_solution");
    assert!(v["cost"].is_null());
}

#[test]
fn replan_bench_json_figures_per_method() {
    let (code, v, err) = run(&[
        "replan-bench",
        "--synthetic",
        "80x60",
        "--changes",
        "6",
        "--seed",
        "3",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    for m in ["borderland", "dstarlite", "dstarlite_grid", "riskastar"] {
        let s = &v["methods"][m];
        assert_eq!(s["samples"], 6, "{m}");
        assert_eq!(s["valid_rate"], 1.0, "{m}: {s}");
        assert!(s["time_ms"]["median"].as_f64().unwrap() >= 0.0);
        assert!(s["time_ms"]["p95"].as_f64().unwrap() >= s["time_ms"]["median"].as_f64().unwrap());
        let c = &s["cost_ratio"];
        if !c["median"].is_null() {
            assert!(c["max"].as_f64().unwrap() >= c["p95"].as_f64().unwrap());
            assert!(c["median"].as_f64().unwrap() >= 0.999, "{m}: {c}");
        }
    }
    // D* Lite is optimal on the grid.
    let g = &v["methods"]["dstarlite_grid"]["cost_ratio"];
    assert!((g["max"].as_f64().unwrap() - 1.0).abs() < 1e-9, "{g}");
    // Same seed, same campaign (times aside), also when every method is timed twice per
    // sample (each repeated run must find the same path, or the command fails).
    let (code, v2, err) = run(&[
        "replan-bench",
        "--synthetic",
        "80x60",
        "--changes",
        "6",
        "--seed",
        "3",
        "--json",
        "--reps",
        "2",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(v["reps"], 1);
    assert_eq!(v2["reps"], 2);
    for m in ["borderland", "dstarlite", "dstarlite_grid", "riskastar"] {
        assert_eq!(
            v["methods"][m]["cost_ratio"], v2["methods"][m]["cost_ratio"],
            "{m}"
        );
        assert_eq!(v2["methods"][m]["samples"], 6, "{m}");
    }
    let (code, _, err) = run(&["replan-bench", "--synthetic", "80x60", "--reps", "0"]);
    assert_ne!(code, 0);
    assert!(err.contains("--reps"), "{err}");
    let (code, _, err) = run(&["replan-bench", "--synthetic", "3x3", "--changes", "1"]);
    assert_ne!(code, 0);
    assert!(err.contains("at least 8x8"), "{err}");
}
