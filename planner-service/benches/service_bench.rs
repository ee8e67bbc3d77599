//! End-to-end benchmark of the planning service on Zenoh (issue 8, "The service end to end").
//!
//! Everything runs in this process on loopback: an in-process Zenoh router on a free
//! `127.0.0.1` port (multicast scouting off, gossip off), the real `riskmap-publisher` and
//! `planner-service` serve loops as its clients, and the benchmark's own client sessions.
//! The map is the built-in city at the paper's second size (339 x 131 cells of 5 m).
//!
//! 1. **Plan query round trip** for 1, 10 and 100 concurrent clients (one Zenoh session
//!    each), in bincode and JSON. The solve time of every query is measured offline in the
//!    same run with the very code the service runs (`planning::plan_request`, median of 5), so
//!    the overhead `round trip - solve` is what the target "p99 <= 5 ms plus solve time"
//!    speaks of; the service's own `plan_time_ms` (arrival to planned, queueing included) is
//!    reported beside it. Every reply is checked against the offline path's cost. A pool of
//!    short missions (a few cells) gives the service's overhead-bound queries per second.
//! 2. **A delta crossing many paths**: N UAVs (liveliness token + plan query each) fly an
//!    east-west corridor; one operator event puts a no-fly zone across it. We time from the
//!    arrival of the publisher's delta at our own subscriber (one loopback hop after the put,
//!    the same hop the planner sees) until the LAST UAV has its new revision on
//!    `riskplan/uav/*/path`. Every new path is checked against the new map (no no-fly cell).
//!    Here the planner is the real `planner-service serve` binary in its own process, so
//!    that memory per held UAV is its RSS before and after registering them, and after the
//!    repairs (the repair threads' workspaces, a new revision per UAV), divided by N. Each N
//!    runs in a fresh child
//!    process of this benchmark (router, publisher, clients) with a fresh planner.
//! 3. **The same repair offline**: the planner's `Fleet` with the same held paths and the
//!    same `M_diff`, timed without Zenoh, and a breakdown of one repair (touch test, core
//!    repair with a fresh or a reused context, Dubins smoothing of the whole path or of the
//!    repaired stretch only, as the fleet does) with `RepairContext::memory_bytes`, so the
//!    numbers above can be explained.
//!
//! Run: `cargo bench -p planner-service --bench service_bench` (add `-- --quick` for a short
//! run; `--clients 1,10`, `--uavs 10,100`, `--only rtt|delta` select parts). Without the
//! `--bench` flag that `cargo bench` passes (e.g. under `cargo test --all-targets`) it only
//! prints how to run it and exits.

use std::future::IntoFuture;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use common::delta::{DiffMap, MapDelta, VersionedMap};
use common::grid::{Cell, Point, RiskGrid};
use common::repair::{
    self as core_repair, CurrentPath, RepairContext, RepairMethod, RepairOptions,
};
use common::riskmodel::Event;
use common::riskmodel::city::{CityParams, try_builtin_city};
use common::rng::SplitMix64;
use common::search::{Budget, PlanOptions};
use common::smooth::Pose;
use common::wire::{
    ErrorCode, EventReply, EventRequest, Goal, Keys, PathReason, PathUpdate, PlanReply,
    PlanRequest, PlannedPath, RequestOptions, Role, UavId, WireEncoding, WireEvent,
};
use planner_service::config::PlannerConfig;
use planner_service::fleet::{Clock, Fleet, FleetConfig};
use planner_service::net::{self, QueryError};
use planner_service::planning::{self, SmoothSettings};
use riskmap_publisher::serve::PublisherConfig;
use serde_json::json;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use zenoh::Session;
use zenoh::sample::Sample;

/// Timeout of every single await on the network.
const T: Duration = Duration::from_secs(60);
/// Cells of the map: the paper's Map 2.
const MAP_W: u32 = 339;
const MAP_H: u32 = 131;
const CELL_M: f64 = 5.0;
/// The corridor the delta UAVs fly (metres north of the south edge) and the no-fly zone
/// that appears across it (x0, y0, x1, y1 in metres).
const CORRIDOR_Y: (f64, f64) = (300.0, 340.0);
const ZONE: [f64; 4] = [840.0, 270.0, 880.0, 370.0];

/// A zone of the same size south of the corridor: the touch test of a UAV that a change
/// does not reach (most of a fleet, for most changes).
const FAR_ZONE: [f64; 4] = [840.0, 20.0, 880.0, 120.0];

// ---------------------------------------------------------------------------------------
// Options.
// ---------------------------------------------------------------------------------------

#[derive(Debug, Clone)]
struct Opts {
    quick: bool,
    clients: Vec<usize>,
    uavs: Vec<usize>,
    rtt: bool,
    delta: bool,
    /// Internal: run one measurement in this (fresh) process and print it as `CHILD {json}`.
    child: Option<Child>,
    /// Where to keep the delta missions between runs (they take minutes to find).
    missions: Option<std::path::PathBuf>,
}

/// The measurements that run in a child process of their own, so that its resident set
/// size shows only what they allocate.
#[derive(Debug, Clone)]
enum Child {
    /// `--child-delta N FILE`: the Zenoh delta run with the first N missions of FILE.
    Delta(usize, std::path::PathBuf),
    /// `--child-fleet N FILE`: the offline fleet with the first N missions of FILE.
    Fleet(usize, std::path::PathBuf),
}

fn parse_list(flag: &str, v: Option<&String>) -> anyhow::Result<Vec<usize>> {
    let v = v.with_context(|| format!("{flag} needs a value, e.g. {flag} 1,10"))?;
    v.split(',')
        .map(|s| {
            s.trim()
                .parse::<usize>()
                .ok()
                .filter(|&n| n > 0)
                .with_context(|| format!("{flag} {v:?}: {s:?} is not a positive integer"))
        })
        .collect()
}

impl Opts {
    fn parse(args: &[String]) -> anyhow::Result<Self> {
        let mut o = Opts {
            quick: false,
            clients: vec![1, 10, 100],
            uavs: vec![10, 100, 1000],
            rtt: true,
            delta: true,
            child: None,
            missions: None,
        };
        let mut it = args.iter().skip(1);
        while let Some(a) = it.next() {
            match a.as_str() {
                "--bench" => {}
                "--quick" => o.quick = true,
                "--clients" => o.clients = parse_list("--clients", it.next())?,
                "--uavs" => o.uavs = parse_list("--uavs", it.next())?,
                "--only" => match it.next().map(String::as_str) {
                    Some("rtt") => o.delta = false,
                    Some("delta") => o.rtt = false,
                    other => bail!("--only {other:?}: expected rtt or delta"),
                },
                "--missions" => {
                    let f = it.next().context("--missions needs a FILE.json")?;
                    o.missions = Some(f.into());
                }
                "--child-delta" | "--child-fleet" => {
                    let n = parse_list(a, it.next())?;
                    let f = it
                        .next()
                        .with_context(|| format!("{a} N FILE: FILE missing"))?;
                    let (n, f) = (n[0], std::path::PathBuf::from(f));
                    o.child = Some(if a == "--child-delta" {
                        Child::Delta(n, f)
                    } else {
                        Child::Fleet(n, f)
                    });
                }
                s if s.starts_with("--") => bail!(
                    "unknown flag {s:?} (known: --quick, --clients L, --uavs L, --only rtt|delta, \
                     --missions FILE)"
                ),
                _ => {} // a cargo bench name filter: there is only one benchmark
            }
        }
        Ok(o)
    }
}

// ---------------------------------------------------------------------------------------
// Small helpers: timeouts, statistics, memory, machine.
// ---------------------------------------------------------------------------------------

async fn within<F: IntoFuture>(what: &str, f: F) -> anyhow::Result<F::Output> {
    tokio::time::timeout(T, f.into_future())
        .await
        .map_err(|_| anyhow::anyhow!("timed out after {T:?}: {what}"))
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1000.0
}

/// Nearest-rank percentile of sorted values.
fn pct(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// CPU time so far of process `pid` (a number or `self`), user and system, its ended
/// threads included (the planner's repair threads end with each change), ns: fields 14 and
/// 15 of `/proc/<pid>/stat`, which Linux gives in USER_HZ ticks, 100 per second (10 ms: a
/// difference of two readings is good to about 20 ms). 0 when the file cannot be read.
/// Under `SERVICE_BENCH_WRAP` the planner's pid is the tool's, which counts only when the
/// tool runs the planner in its own process.
fn cpu_ns(pid: &str) -> u64 {
    let Ok(s) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return 0;
    };
    // The fields after the command name, which is in parentheses and may hold spaces.
    let rest = s.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<u64> = rest
        .split_whitespace()
        .skip(11)
        .take(2)
        .filter_map(|v| v.parse().ok())
        .collect();
    f.iter().sum::<u64>() * 10_000_000
}

/// Resident set size of this process, bytes (`/proc/self/statm`, field 2, 4 KiB pages).
fn rss_bytes() -> u64 {
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| s.split_whitespace().nth(1)?.parse::<u64>().ok())
        .map_or(0, |pages| pages * 4096)
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{cpu}, {cores} cores")
}

fn free_port() -> anyhow::Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free port")?;
    Ok(l.local_addr()?.port())
}

fn enc_name(e: WireEncoding) -> &'static str {
    match e {
        WireEncoding::Bincode => "bincode",
        WireEncoding::Json => "json",
    }
}

// ---------------------------------------------------------------------------------------
// The nodes.
// ---------------------------------------------------------------------------------------

struct Node {
    stop: watch::Sender<bool>,
    handle: JoinHandle<anyhow::Result<()>>,
    session: Session,
}

impl Node {
    async fn stop(self) -> anyhow::Result<()> {
        let _ = self.stop.send(true);
        within("node stops", self.handle).await???;
        within("node session closes", self.session.close())
            .await?
            .map_err(|e| anyhow::anyhow!("{e}"))
    }
}

async fn client(port: u16) -> anyhow::Result<Session> {
    within("client session", net::open(net::loopback_client(port))).await?
}

async fn start_publisher(port: u16, grid: &RiskGrid, epoch: u64) -> anyhow::Result<Node> {
    let session = client(port).await?;
    let cfg = PublisherConfig {
        grid: Some(grid.clone()),
        epoch: Some(epoch),
        tick_ms: 50,
        heartbeat_ms: 1000,
        ..PublisherConfig::default()
    };
    let (stop, rx) = watch::channel(false);
    let handle = tokio::spawn(riskmap_publisher::serve::run(session.clone(), cfg, rx));
    Ok(Node {
        stop,
        handle,
        session,
    })
}

async fn start_planner(port: u16, cfg: PlannerConfig) -> anyhow::Result<Node> {
    let session = client(port).await?;
    let (stop, rx) = watch::channel(false);
    let handle = tokio::spawn(planner_service::serve::run(session.clone(), cfg, rx));
    Ok(Node {
        stop,
        handle,
        session,
    })
}

/// The real `planner-service serve` binary in a process of its own (the delta runs): its
/// resident set size is then the planner's alone.
struct PlannerProcess {
    child: std::process::Child,
    /// Its config file, kept until the planner stops (it reads it at start).
    _config: Option<tempfile::NamedTempFile>,
}

impl PlannerProcess {
    fn start(port: u16) -> anyhow::Result<Self> {
        let exe = env!("CARGO_BIN_EXE_planner-service");
        // Profiling hook: SERVICE_BENCH_WRAP="heaptrack -o FILE" (or "perf record -g -o
        // FILE --") runs the planner under that tool (the RSS figures then include it).
        let wrap = std::env::var("SERVICE_BENCH_WRAP").unwrap_or_default();
        let mut words = wrap.split_whitespace();
        let mut cmd = match words.next() {
            Some(tool) => {
                let mut c = std::process::Command::new(tool);
                c.args(words).arg(exe);
                c
            }
            None => std::process::Command::new(exe),
        };
        // Its own process group, so that a stop reaches a wrapped planner too.
        use std::os::unix::process::CommandExt;
        cmd.process_group(0)
            .args(["serve", "--mode", "client", "--connect"])
            .arg(format!("tcp/127.0.0.1:{port}"));
        // SERVICE_BENCH_NO_SHARE=1: the planner repairs every UAV on its own (see
        // `planner_config`), through a config file of its own.
        let config = if no_share() {
            let f = tempfile::NamedTempFile::new().context("planner config file")?;
            std::fs::write(f.path(), "share_repairs = false\n")
                .context("writing the planner config")?;
            cmd.arg("--config").arg(f.path());
            Some(f)
        } else {
            None
        };
        let child = cmd
            // Warnings only, like the in-process services: one info line per published
            // path would be part of the timing.
            .env(
                "RUST_LOG",
                std::env::var("RUST_LOG").unwrap_or_else(|_| "warn".into()),
            )
            .stdout(std::process::Stdio::null())
            .spawn()
            .with_context(|| format!("starting {exe} serve"))?;
        Ok(Self {
            child,
            _config: config,
        })
    }

    /// CPU time of the planner process's threads so far, ns ([`cpu_ns`]).
    fn cpu_ns(&self) -> u64 {
        cpu_ns(&self.child.id().to_string())
    }

    /// Resident set size of the planner process, bytes.
    fn rss_bytes(&self) -> u64 {
        std::fs::read_to_string(format!("/proc/{}/statm", self.child.id()))
            .ok()
            .and_then(|s| s.split_whitespace().nth(1)?.parse::<u64>().ok())
            .map_or(0, |pages| pages * 4096)
    }

    /// SIGTERM (the service's clean shutdown), then SIGKILL after 5 s (in `drop`).
    fn stop(mut self) {
        self.signal("-TERM");
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(5) {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Signals the planner's whole process group (the planner and any wrapper).
    fn signal(&self, sig: &str) {
        let _ = std::process::Command::new("kill")
            .args([sig, "--", &format!("-{}", self.child.id())])
            .status();
    }
}

impl Drop for PlannerProcess {
    /// Also on an error path: never leave a planner running.
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.signal("-KILL");
            let _ = self.child.wait();
        }
    }
}

/// Waits until the planner answers and has the map of `epoch`: a start outside the map is
/// refused with `start_outside_map` only once a map is there (and no UAV gets held).
async fn wait_ready(c: &Session, epoch_hint: &str) -> anyhow::Result<()> {
    let keys = Keys::default();
    let id = UavId::new("probe")?;
    let req = PlanRequest {
        uav_id: id.clone(),
        request_id: 0,
        start: Pose {
            x_m: -10.0,
            y_m: -10.0,
            heading_rad: 0.0,
        },
        goal: Goal {
            x_m: 10.0,
            y_m: 10.0,
            heading_rad: None,
        },
        options: RequestOptions::default(),
    };
    within(&format!("planner ready ({epoch_hint})"), async {
        loop {
            let r: Result<PlanReply, QueryError> = net::query(
                c,
                &keys.plan(&id),
                &req,
                WireEncoding::Bincode,
                Duration::from_secs(5),
            )
            .await;
            match r {
                Err(e) if e.code() == Some(ErrorCode::StartOutsideMap) => return,
                _ => tokio::time::sleep(Duration::from_millis(50)).await,
            }
        }
    })
    .await
}

// ---------------------------------------------------------------------------------------
// Map, missions and the offline reference.
// ---------------------------------------------------------------------------------------

fn city_grid() -> anyhow::Result<RiskGrid> {
    let p = CityParams {
        width_m: MAP_W as f64 * CELL_M,
        height_m: MAP_H as f64 * CELL_M,
        cell_size_m: CELL_M,
        seed: 1,
        ..CityParams::default()
    };
    let world = try_builtin_city(&p).map_err(|e| anyhow::anyhow!("built-in city: {e}"))?;
    let g = world.risk_grid();
    if (g.width(), g.height()) != (MAP_W, MAP_H) {
        bail!(
            "the built-in city came out {} x {}, expected {MAP_W} x {MAP_H}",
            g.width(),
            g.height()
        );
    }
    Ok(g)
}

fn smooth_settings(cfg: &PlannerConfig) -> SmoothSettings {
    SmoothSettings {
        default_turn_radius_m: cfg.turn_radius_m,
        min_turn_radius_m: cfg.min_turn_radius_m,
    }
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Mission {
    start: Pose,
    goal: Goal,
    /// Offline result of the same request: the path (for the cost check and the offline
    /// fleet), the goal cell, and the median solve time of `reps` runs.
    path: PlannedPath,
    goal_cell: Cell,
    solve_ms: f64,
}

impl Mission {
    fn request(&self, id: &UavId, request_id: u64) -> PlanRequest {
        PlanRequest {
            uav_id: id.clone(),
            request_id,
            start: self.start,
            goal: self.goal,
            options: RequestOptions::default(),
        }
    }
}

/// Plans `start -> goal` offline exactly as the service does (median of `reps` timings:
/// the service plans each query once, so the minimum would flatter the solve time).
fn offline_mission(
    map: &VersionedMap,
    smooth: &SmoothSettings,
    start: Point,
    goal: Point,
    reps: usize,
) -> Option<Mission> {
    let heading = (goal.y_m - start.y_m).atan2(goal.x_m - start.x_m);
    let mut m = Mission {
        start: Pose {
            x_m: start.x_m,
            y_m: start.y_m,
            heading_rad: heading,
        },
        goal: Goal {
            x_m: goal.x_m,
            y_m: goal.y_m,
            heading_rad: None,
        },
        path: PlannedPath {
            cells: Vec::new(),
            waypoints: Vec::new(),
            trajectory: None,
            start: Pose {
                x_m: 0.0,
                y_m: 0.0,
                heading_rad: 0.0,
            },
            metrics: common::wire::PathMetrics {
                grid_cost: 0.0,
                grid_length_m: 0.0,
                cost: 0.0,
                length_m: 0.0,
                avg_risk: 0.0,
                trajectory_length_m: None,
                expanded: 0,
                plan_time_ms: 0.0,
            },
        },
        goal_cell: Cell::new(0, 0),
        solve_ms: 0.0,
    };
    let id = UavId::new("offline").expect("valid id");
    let req = m.request(&id, 0);
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        let (path, gc) =
            planning::plan_request(map, &req, smooth, &Budget::unlimited(), &|| 0.0).ok()?;
        times.push(ms(t.elapsed()));
        m.path = path;
        m.goal_cell = gc;
    }
    m.solve_ms = pct(&sorted(times), 50.0);
    Some(m)
}

fn random_flyable(grid: &RiskGrid, rng: &mut SplitMix64, x: (f64, f64), y: (f64, f64)) -> Point {
    loop {
        let p = Point::new(rng.range_f64(x.0, x.1), rng.range_f64(y.0, y.1));
        if grid.cell_at(p).is_some_and(|c| !grid.is_no_fly(c)) {
            return p;
        }
    }
}

/// Missions for the round-trip runs: `long` ones across the city (at least 300 m), or short
/// ones (10 to 25 m) whose solve time is negligible.
fn rtt_pool(map: &VersionedMap, smooth: &SmoothSettings, n: usize, long: bool) -> Vec<Mission> {
    let g = &map.grid;
    let mut rng = SplitMix64::new(if long { 0x5eed_0001 } else { 0x5eed_0002 });
    let mut out = Vec::new();
    while out.len() < n {
        let s = random_flyable(
            g,
            &mut rng,
            (1.0, g.width_m() - 1.0),
            (1.0, g.height_m() - 1.0),
        );
        let goal = if long {
            random_flyable(
                g,
                &mut rng,
                (1.0, g.width_m() - 1.0),
                (1.0, g.height_m() - 1.0),
            )
        } else {
            let a = rng.range_f64(0.0, std::f64::consts::TAU);
            let r = rng.range_f64(10.0, 25.0);
            Point::new(s.x_m + r * a.cos(), s.y_m + r * a.sin())
        };
        let d = s.dist(goal);
        if (long && d < 300.0) || !g.contains_point(goal) {
            continue;
        }
        if let Some(m) = offline_mission(map, smooth, s, goal, 5) {
            out.push(m);
        }
    }
    out
}

/// The grid after the publisher paints the no-fly zone (its own code, so the check map is
/// the planner's map).
fn with_zone(g: &RiskGrid, rect: [f64; 4]) -> anyhow::Result<RiskGrid> {
    let mut src = riskmap_publisher::source::GridSource::new(g.clone());
    src.try_inject(no_fly(rect), 0.0)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut m = VersionedMap::new(g.clone(), 0, 0);
    m.apply(&MapDelta {
        epoch: 0,
        base_version: 0,
        version: 1,
        patches: src.advance_to(0.0),
    })?;
    Ok(m.grid)
}

fn no_fly(rect: [f64; 4]) -> Event {
    Event::NoFlyZone {
        polygon: None,
        rect: Some(rect),
        duration_s: None,
    }
}

/// True when the planner will see this held path as touched by `diff`: the same test from
/// the same predicted pose (no state reported yet = the path's start).
fn touched(grid: &RiskGrid, diff: &DiffMap, path: &PlannedPath) -> bool {
    let pred = planning::predict(path, path.start, 0.0);
    let rest = planning::remaining_points(path, &pred);
    planning::touches_diff(grid, diff, &rest, path.trajectory.as_ref(), pred.traj_s_m)
}

/// `n` corridor missions (west to east) whose offline path crosses the zone. Candidates
/// are drawn in a fixed order and planned on two threads in batches; the first `n` that
/// cross, in draw order, are kept (deterministic).
fn corridor_missions(
    map: &VersionedMap,
    smooth: &SmoothSettings,
    diff: &DiffMap,
    n: usize,
) -> anyhow::Result<(Vec<Mission>, usize)> {
    let g = &map.grid;
    let mut rng = SplitMix64::new(0xc0de_5eed);
    let mut out = Vec::new();
    let mut tried = 0usize;
    const BATCH: usize = 256;
    while out.len() < n {
        if tried > 50 * n + 1000 {
            bail!(
                "only {} of {tried} corridor missions cross the zone {ZONE:?}: move it",
                out.len()
            );
        }
        let cands: Vec<(Point, Point)> = (0..BATCH)
            .map(|_| {
                let s = random_flyable(g, &mut rng, (20.0, 600.0), CORRIDOR_Y);
                let goal = random_flyable(g, &mut rng, (1100.0, g.width_m() - 20.0), CORRIDOR_Y);
                (s, goal)
            })
            .collect();
        let eval = |part: &[(Point, Point)]| -> Vec<Option<Mission>> {
            part.iter()
                .map(|&(s, goal)| {
                    offline_mission(map, smooth, s, goal, 1).filter(|m| touched(g, diff, &m.path))
                })
                .collect()
        };
        let (a, b) = cands.split_at(BATCH / 2);
        let (ra, rb) = std::thread::scope(|sc| {
            let h = sc.spawn(|| eval(b));
            (eval(a), h.join())
        });
        let rb = rb.map_err(|_| anyhow::anyhow!("mission planning thread panicked"))?;
        for m in ra.into_iter().chain(rb) {
            if out.len() >= n {
                break;
            }
            tried += 1;
            out.extend(m);
        }
    }
    Ok((out, tried))
}

fn path_is_safe(grid: &RiskGrid, p: &PlannedPath) -> bool {
    planning::path_is_clear(grid, &p.waypoints)
        && p.trajectory.as_ref().is_none_or(|t| t.is_clear(grid))
}

// ---------------------------------------------------------------------------------------
// Part 1: plan query round trips.
// ---------------------------------------------------------------------------------------

#[derive(Debug, Default)]
struct Rtt {
    rtt_ms: Vec<f64>,
    /// Round trip minus the offline solve time of the same query.
    over_offline_ms: Vec<f64>,
    /// Round trip minus the service's own `plan_time_ms`.
    over_service_ms: Vec<f64>,
    solve_ms: Vec<f64>,
    service_ms: Vec<f64>,
    wrong: usize,
    errors: Vec<String>,
    wall: Duration,
}

#[allow(clippy::too_many_arguments)]
async fn rtt_level(
    sessions: &[Session],
    clients: usize,
    per_client: usize,
    pool: Arc<Vec<Mission>>,
    enc: WireEncoding,
    tag: &str,
    map: &Arc<VersionedMap>,
    smooth: SmoothSettings,
) -> Rtt {
    let keys = Keys::default();
    let paired = (clients == 1).then(|| (map.clone(), smooth));
    let t0 = Instant::now();
    let mut tasks = Vec::new();
    for i in 0..clients {
        let s = sessions[i % sessions.len()].clone();
        let pool = pool.clone();
        let keys = keys.clone();
        let paired = paired.clone();
        let id = UavId::new(format!("rtt-{tag}-{i}")).expect("valid id");
        tasks.push(tokio::spawn(async move {
            let mut out = Vec::with_capacity(per_client);
            for q in 0..per_client {
                let m = &pool[(i * 7919 + q * 31) % pool.len()];
                let req = m.request(&id, q as u64 + 1);
                let t = Instant::now();
                let r: Result<PlanReply, QueryError> =
                    net::query(&s, &keys.plan(&id), &req, enc, T).await;
                let rtt = ms(t.elapsed());
                // One client: solve the same query again right away, under the same machine
                // load (the machine is shared), for a paired overhead. More clients: the
                // pool's median (solving here would load the cores the service needs).
                let solve = match &paired {
                    Some((map, smooth)) => {
                        let (map, smooth, req) = (map.clone(), *smooth, req.clone());
                        tokio::task::spawn_blocking(move || {
                            let t = Instant::now();
                            let _ = planning::plan_request(
                                &map,
                                &req,
                                &smooth,
                                &Budget::unlimited(),
                                &|| 0.0,
                            );
                            ms(t.elapsed())
                        })
                        .await
                        .unwrap_or(m.solve_ms)
                    }
                    None => m.solve_ms,
                };
                out.push(r.map(|rep| (rtt, solve, rep, m.path.metrics.cost)));
            }
            out
        }));
    }
    let mut res = Rtt::default();
    for t in tasks {
        let Ok(list) = t.await else {
            res.errors.push("client task panicked".into());
            continue;
        };
        for r in list {
            match r {
                Ok((rtt, solve, rep, cost)) => {
                    let c = rep.path.metrics.cost;
                    if (c - cost).abs() > 1e-9 * cost.abs().max(1.0) {
                        res.wrong += 1;
                    }
                    let svc = rep.path.metrics.plan_time_ms;
                    res.rtt_ms.push(rtt);
                    res.solve_ms.push(solve);
                    res.service_ms.push(svc);
                    res.over_offline_ms.push(rtt - solve);
                    res.over_service_ms.push(rtt - svc);
                }
                Err(e) => res.errors.push(e.to_string()),
            }
        }
    }
    res.wall = t0.elapsed();
    res
}

async fn part_rtt(
    opts: &Opts,
    port: u16,
    grid: &RiskGrid,
    rows: &mut Vec<serde_json::Value>,
) -> anyhow::Result<()> {
    let pcfg = PlannerConfig::default();
    let smooth = smooth_settings(&pcfg);
    let map = Arc::new(VersionedMap::new(grid.clone(), 1, 0));
    let n_pool = if opts.quick { 40 } else { 120 };
    let t = Instant::now();
    let long = Arc::new(rtt_pool(&map, &smooth, n_pool, true));
    let short = Arc::new(rtt_pool(&map, &smooth, n_pool, false));
    let solve = sorted(long.iter().map(|m| m.solve_ms).collect());
    let solve_short = sorted(short.iter().map(|m| m.solve_ms).collect());
    println!(
        "\nround trip: {} long missions (solve p50 {:.2} ms, p99 {:.2} ms) and {} short ones \
         (solve p50 {:.3} ms) planned offline in {:.1} s",
        long.len(),
        pct(&solve, 50.0),
        pct(&solve, 99.0),
        short.len(),
        pct(&solve_short, 50.0),
        t.elapsed().as_secs_f64()
    );

    let publ = start_publisher(port, grid, 1).await?;
    let planner = start_planner(port, pcfg.clone()).await?;
    let max_c = opts.clients.iter().copied().max().unwrap_or(1);
    let mut sessions = Vec::new();
    for _ in 0..max_c {
        sessions.push(client(port).await?);
    }
    wait_ready(&sessions[0], "round trip").await?;
    // Warm-up: every session once (the first query on a session declares its routes).
    let _ = rtt_level(
        &sessions,
        max_c,
        1,
        short.clone(),
        WireEncoding::Bincode,
        "warm",
        &map,
        smooth,
    )
    .await;

    println!(
        "\n| mix | enc | clients | queries | rtt p50 ms | rtt p99 ms | solve p50 ms | \
         rtt-solve p50 | rtt-solve p99 | rtt-service p99 | service p99 ms | q/s | wrong | errors |"
    );
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (mix, pool) in [("city", &long), ("short", &short)] {
        for enc in [WireEncoding::Bincode, WireEncoding::Json] {
            for &c in &opts.clients {
                let total = match (opts.quick, mix) {
                    (true, "city") => 60.max(c * 2),
                    (true, _) => 200.max(c * 4),
                    (false, "city") => 300.max(c * 5),
                    (false, _) => 1000.max(c * 20),
                };
                let per = total.div_ceil(c);
                let tag = format!("{mix}-{}-{c}", enc_name(enc));
                let r = rtt_level(&sessions, c, per, pool.clone(), enc, &tag, &map, smooth).await;
                let n = r.rtt_ms.len();
                let rtt = sorted(r.rtt_ms.clone());
                let sol = sorted(r.solve_ms.clone());
                let oo = sorted(r.over_offline_ms.clone());
                let os = sorted(r.over_service_ms.clone());
                let sv = sorted(r.service_ms.clone());
                let qps = n as f64 / r.wall.as_secs_f64();
                println!(
                    "| {mix} | {} | {c} | {n} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | \
                     {:.2} | {:.0} | {} | {} |",
                    enc_name(enc),
                    pct(&rtt, 50.0),
                    pct(&rtt, 99.0),
                    pct(&sol, 50.0),
                    pct(&oo, 50.0),
                    pct(&oo, 99.0),
                    pct(&os, 99.0),
                    pct(&sv, 99.0),
                    qps,
                    r.wrong,
                    r.errors.len()
                );
                if let Some(e) = r.errors.first() {
                    println!("  first error: {e}");
                }
                rows.push(json!({
                    "part": "rtt", "mix": mix, "encoding": enc_name(enc), "clients": c,
                    "queries": n, "rtt_p50_ms": pct(&rtt, 50.0), "rtt_p99_ms": pct(&rtt, 99.0),
                    "solve_p50_ms": pct(&sol, 50.0), "solve_p99_ms": pct(&sol, 99.0),
                    "overhead_vs_offline_p50_ms": pct(&oo, 50.0),
                    "overhead_vs_offline_p99_ms": pct(&oo, 99.0),
                    "overhead_vs_service_p50_ms": pct(&os, 50.0),
                    "overhead_vs_service_p99_ms": pct(&os, 99.0),
                    "service_plan_time_p99_ms": pct(&sv, 99.0),
                    "qps": qps, "wrong": r.wrong, "errors": r.errors.len(),
                }));
            }
        }
    }
    for s in sessions {
        let _ = within("client close", s.close()).await;
    }
    planner.stop().await?;
    publ.stop().await?;
    Ok(())
}

// ---------------------------------------------------------------------------------------
// Part 2: a delta crossing many paths.
// ---------------------------------------------------------------------------------------

/// The service's fleet settings, built from the planner config the same way the serve loop
/// builds them.
fn fleet_config(cfg: &PlannerConfig) -> anyhow::Result<FleetConfig> {
    let st = cfg.validate()?;
    Ok(FleetConfig {
        repair: st.repair_method,
        smooth: SmoothSettings {
            default_turn_radius_m: st.turn_radius_m,
            min_turn_radius_m: st.min_turn_radius_m,
        },
        prediction_latency_s: st.prediction_latency_s,
        max_state_age_s: 5.0,
        uav_grace_s: st.uav_grace_s,
        repair_timeout_s: st.repair_timeout.as_secs_f64(),
        max_expansions: st.max_expansions,
        max_uavs: st.max_uavs,
        repair_threads: 0,
        share_repairs: st.share_repairs,
    })
}

#[derive(Debug, Clone, Copy)]
struct Mono(Instant);
impl Clock for Mono {
    fn now_s(&self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
}

#[derive(Debug, Default)]
struct DeltaRun {
    register_s: f64,
    /// From the delta's arrival at our subscriber.
    first_ms: f64,
    last_ms: f64,
    /// From sending the operator event (publisher work included).
    last_from_event_ms: f64,
    updated: usize,
    unexpected: usize,
    unsafe_paths: usize,
    reasons: std::collections::BTreeMap<String, usize>,
    rss_registered_per_uav: f64,
    rss_repaired_per_uav: f64,
    /// CPU time of the planner's threads from the event to the last update, ms: less
    /// noisy than the wall clock on a shared VM, and it counts all of the planner's work.
    planner_cpu_ms: f64,
    /// The same for this process (router, publisher, the subscriber of the updates).
    bench_cpu_ms: f64,
}

type Arrival = (Instant, Sample);

/// The first fields of a path update, in their wire order.
#[derive(Debug, serde::Deserialize)]
struct UpdateHead {
    uav_id: UavId,
    revision: u64,
    map_epoch: u64,
    map_version: u64,
    reason: PathReason,
}

/// A path update's head, without decoding its path.
fn update_head(s: &Sample) -> anyhow::Result<UpdateHead> {
    let enc = net::wire_encoding(s.encoding())?;
    let bytes = s.payload().to_bytes();
    Ok(common::wire::decode_prefix::<PathUpdate, UpdateHead>(
        &bytes, enc,
    )?)
}

async fn delta_level(
    port: u16,
    grid: &RiskGrid,
    grid1: &RiskGrid,
    missions: &[Mission],
    epoch: u64,
) -> anyhow::Result<DeltaRun> {
    let keys = Keys::default();
    let n = missions.len();
    let mut run = DeltaRun::default();
    let publ = start_publisher(port, grid, epoch).await?;
    let planner = PlannerProcess::start(port)?;
    let c = client(port).await?;
    // Callbacks stamp the arrival time and hand the sample over: a bounded FIFO handler
    // would block Zenoh's receive path once 256 updates queue up.
    let (tx, mut paths) = mpsc::unbounded_channel::<Arrival>();
    let _path_sub = within(
        "path subscriber",
        c.declare_subscriber(keys.path_any()).callback(move |s| {
            let _ = tx.send((Instant::now(), s));
        }),
    )
    .await?
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    let delta_at: Arc<Mutex<Option<Instant>>> = Arc::default();
    let da = delta_at.clone();
    let _delta_sub = within(
        "delta subscriber",
        c.declare_subscriber(keys.delta()).callback(move |_| {
            da.lock().unwrap().get_or_insert_with(Instant::now);
        }),
    )
    .await?
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    wait_ready(&c, &format!("delta run, {n} UAVs")).await?;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let rss0 = planner.rss_bytes();

    // Register: a liveliness token and a plan query per UAV (4 in flight).
    let t_reg = Instant::now();
    let ids: Vec<UavId> = (0..n)
        .map(|i| UavId::new(format!("uav-{i:04}")).expect("valid id"))
        .collect();
    let mut tokens = Vec::with_capacity(n);
    for id in &ids {
        let key = keys.alive(Role::Uav, id.as_str())?;
        tokens.push(
            within("uav token", c.liveliness().declare_token(key))
                .await?
                .map_err(|e| anyhow::anyhow!("{e}"))?,
        );
    }
    let revisions: Arc<Mutex<Vec<u64>>> = Arc::new(Mutex::new(vec![0; n]));
    let next = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let shared_missions: Arc<Vec<Mission>> = Arc::new(missions.to_vec());
    let mut workers = Vec::new();
    for _ in 0..4 {
        let (c, keys, ids) = (c.clone(), keys.clone(), ids.clone());
        let (revisions, next, ms_) = (revisions.clone(), next.clone(), shared_missions.clone());
        workers.push(tokio::spawn(async move {
            loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if i >= ids.len() {
                    return Ok::<(), anyhow::Error>(());
                }
                let req = ms_[i].request(&ids[i], i as u64);
                let rep: PlanReply =
                    net::query(&c, &keys.plan(&ids[i]), &req, WireEncoding::Bincode, T)
                        .await
                        .with_context(|| format!("registering {}", ids[i]))?;
                let want = ms_[i].path.metrics.cost;
                if (rep.path.metrics.cost - want).abs() > 1e-9 * want.max(1.0) {
                    bail!(
                        "{}: the service's path costs {} but the offline one {want}",
                        ids[i],
                        rep.path.metrics.cost
                    );
                }
                revisions.lock().unwrap()[i] = rep.revision;
            }
        }));
    }
    for w in workers {
        within("registration", w).await???;
    }
    // The "planned" updates, one per UAV.
    let mut planned = 0;
    while planned < n {
        let (_, s) = within("planned updates", paths.recv())
            .await?
            .context("path channel closed")?;
        let up: PathUpdate = net::decode_sample(&s)?;
        if up.reason == PathReason::Planned {
            planned += 1;
        }
    }
    run.register_s = t_reg.elapsed().as_secs_f64();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let rss1 = planner.rss_bytes();
    run.rss_registered_per_uav = (rss1 as f64 - rss0 as f64) / n as f64;

    // The delta.
    let revisions = revisions.lock().unwrap().clone();
    let index: std::collections::HashMap<UavId, usize> = ids
        .iter()
        .cloned()
        .enumerate()
        .map(|(i, id)| (id, i))
        .collect();
    let (cpu_planner0, cpu_bench0) = (planner.cpu_ns(), cpu_ns("self"));
    let t_event = Instant::now();
    let req = EventRequest {
        request_id: 1,
        event: WireEvent(no_fly(ZONE)),
        at_s: None,
    };
    let ev: EventReply = net::query(&c, &keys.events(), &req, WireEncoding::Bincode, T).await?;
    if ev.map_version != 1 {
        bail!("the event made map version {}, expected 1", ev.map_version);
    }
    let mut done = vec![false; n];
    let mut last = t_event;
    let mut first: Option<Instant> = None;
    // Checked once the last one is in: on this 2-core machine the checks would take CPU
    // from the planner while it is still repairing, and the UAVs are not on this machine.
    let mut to_check: Vec<Sample> = Vec::with_capacity(n);
    while run.updated < n {
        let (at, s) = within("repaired paths", paths.recv())
            .await
            .with_context(|| format!("{} of {n} UAVs got a new revision", run.updated))?
            .context("path channel closed")?;
        // Only the head is read while the planner repairs (the path is decoded with the
        // checks below): the UAVs are not on this machine either.
        let up = update_head(&s)?;
        let Some(&i) = index.get(&up.uav_id) else {
            run.unexpected += 1;
            continue;
        };
        if up.map_epoch != epoch || up.map_version != 1 || up.revision <= revisions[i] || done[i] {
            run.unexpected += 1;
            continue;
        }
        done[i] = true;
        run.updated += 1;
        *run.reasons.entry(format!("{:?}", up.reason)).or_default() += 1;
        to_check.push(s);
        first.get_or_insert(at);
        last = last.max(at);
    }
    run.planner_cpu_ms = planner.cpu_ns().saturating_sub(cpu_planner0) as f64 / 1e6;
    run.bench_cpu_ms = cpu_ns("self").saturating_sub(cpu_bench0) as f64 / 1e6;
    let mut paths_in = Vec::with_capacity(to_check.len());
    for s in &to_check {
        paths_in.push(net::decode_sample::<PathUpdate>(s)?.path);
    }
    run.unsafe_paths = paths_in.iter().filter(|p| !path_is_safe(grid1, p)).count();
    let t_delta = delta_at
        .lock()
        .unwrap()
        .context("our delta subscriber saw no delta")?;
    run.first_ms = ms(first.unwrap_or(t_delta).saturating_duration_since(t_delta));
    run.last_ms = ms(last.saturating_duration_since(t_delta));
    run.last_from_event_ms = ms(last.saturating_duration_since(t_event));
    // Anything else in flight (there should be nothing).
    tokio::time::sleep(Duration::from_millis(500)).await;
    while let Ok((_, _s)) = paths.try_recv() {
        run.unexpected += 1;
    }
    let rss2 = planner.rss_bytes();
    run.rss_repaired_per_uav = (rss2 as f64 - rss0 as f64) / n as f64;

    drop(tokens);
    within("bench session closes", c.close())
        .await?
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    tokio::task::spawn_blocking(move || planner.stop()).await?;
    publ.stop().await?;
    Ok(run)
}

/// The same repair without Zenoh: the planner's `Fleet` holding the same paths.
#[derive(Debug, Default)]
struct Offline {
    fleet_ms: f64,
    fleet_updates: usize,
    fleet_rss_held_per_uav: f64,
    fleet_rss_repaired_per_uav: f64,
}

fn offline_fleet(
    cfg: &PlannerConfig,
    map0: &VersionedMap,
    map1: &VersionedMap,
    diff: &DiffMap,
    missions: &[Mission],
) -> anyhow::Result<Offline> {
    let n = missions.len();
    let r0 = rss_bytes();
    let mut fleet = Fleet::new(fleet_config(cfg)?, 0);
    for (i, m) in missions.iter().enumerate() {
        let id = UavId::new(format!("off-{i:04}"))?;
        fleet.on_alive(&id);
        // The planner checked the curve on this map before it published it; the record of
        // that check does not travel with the mission file.
        let mut path = m.path.clone();
        if let Some(t) = path.trajectory.as_mut()
            && !t
                .check_for_flight(&map0.grid, common::smooth::FLIGHT_SAMPLE_STEP_M, None)
                .0
        {
            bail!("mission {i}: its curve fails the planner's check on the map it was planned on");
        }
        fleet.hold(
            &id,
            map0,
            m.goal,
            m.goal_cell,
            RequestOptions::default(),
            path,
            WireEncoding::Bincode,
        )?;
    }
    let r1 = rss_bytes();
    let clock = Mono(Instant::now());
    let t = Instant::now();
    let ups = fleet.on_map_change(map1, diff, &clock);
    let fleet_ms = ms(t.elapsed());
    let r2 = rss_bytes();
    // `SERVICE_BENCH_DUMP=FILE`: the updates as JSON (repair times zeroed), so that two
    // builds can be compared for the same results.
    if let Some(f) = std::env::var_os("SERVICE_BENCH_DUMP") {
        let mut ups = ups.clone();
        for u in &mut ups {
            u.path.metrics.plan_time_ms = 0.0;
        }
        std::fs::write(&f, serde_json::to_vec(&ups)?)
            .with_context(|| format!("writing {}", f.to_string_lossy()))?;
    }
    let out = Offline {
        fleet_ms,
        fleet_updates: ups.len(),
        fleet_rss_held_per_uav: (r1 as f64 - r0 as f64) / n as f64,
        fleet_rss_repaired_per_uav: (r2 as f64 - r0 as f64) / n as f64,
    };
    drop(ups);
    drop(fleet);
    Ok(out)
}

/// Where one repair's time goes, averaged over `missions`: the touch test, the core repair
/// with a fresh context (what a repair thread does at its first repair) and with one context
/// reused for all (every later one), and the Dubins smoothing of the result: of the whole
/// path, and keeping the old curve outside the repaired stretch (what the fleet does).
#[derive(Debug, Default)]
struct Breakdown {
    touch_us: f64,
    /// The touch test against a change at `FAR_ZONE`, and how many of the paths it reached.
    touch_far_us: f64,
    touch_far_hits: usize,
    repair_fresh_us: f64,
    repair_reused_us: f64,
    smooth_us: f64,
    /// Re-smoothing that keeps the old curve outside the repaired stretch (what the fleet
    /// does), and the share of legs it kept.
    resmooth_us: f64,
    kept_legs: usize,
    all_legs: usize,
    ctx_bytes: usize,
    /// Mean JSON size of a held path (a proxy for its heap size: numbers as text).
    path_json_bytes: f64,
}

fn breakdown(
    cfg: &PlannerConfig,
    maps: (&VersionedMap, &VersionedMap),
    diff: &DiffMap,
    missions: &[Mission],
) -> anyhow::Result<Breakdown> {
    let (map0, map1) = maps;
    let grid = &map1.grid;
    let n = missions.len() as f64;
    let mut b = Breakdown::default();
    let far = with_zone(&map0.grid, FAR_ZONE)?;
    let far_diff = DiffMap::between(&map0.grid, &far)?;
    let mut reused = RepairContext::new();
    // As the planner's fleet repairs: shortcuts keep the flight clearance of the curve.
    let ropts = RepairOptions {
        plan: PlanOptions::default(),
        post_optimize: true,
        clearance_m: common::smooth::flight_clearance_m(grid),
        ..RepairOptions::default()
    };
    for m in missions {
        let p = &m.path;
        b.path_json_bytes += serde_json::to_vec(p).map_or(0, |v| v.len()) as f64 / n;
        let t = Instant::now();
        std::hint::black_box(touched(grid, diff, p));
        b.touch_us += t.elapsed().as_secs_f64() * 1e6 / n;
        let t = Instant::now();
        let hit = std::hint::black_box(touched(&far, &far_diff, p));
        b.touch_far_us += t.elapsed().as_secs_f64() * 1e6 / n;
        b.touch_far_hits += hit as usize;
        let pred = planning::predict(p, p.start, 0.0);
        let rest = CurrentPath::new(planning::remaining_points(p, &pred));
        let budget = Budget::unlimited();
        let mut fresh = RepairContext::new();
        let t = Instant::now();
        let r = core_repair::repair(
            RepairMethod::Borderland,
            &mut fresh,
            grid,
            diff,
            &rest,
            m.goal_cell,
            &ropts,
            &budget,
        );
        b.repair_fresh_us += t.elapsed().as_secs_f64() * 1e6 / n;
        b.ctx_bytes = b.ctx_bytes.max(fresh.memory_bytes());
        drop(fresh);
        let t = Instant::now();
        std::hint::black_box(core_repair::repair(
            RepairMethod::Borderland,
            &mut reused,
            grid,
            diff,
            &rest,
            m.goal_cell,
            &ropts,
            &budget,
        ))
        .ok();
        b.repair_reused_us += t.elapsed().as_secs_f64() * 1e6 / n;
        if let Ok(r) = r
            && let Some(poly) = r.path
        {
            let t = Instant::now();
            std::hint::black_box(planning::smooth(
                grid,
                &poly.points,
                cfg.turn_radius_m,
                cfg.min_turn_radius_m,
                pred.pose.heading_rad,
                None,
            ));
            b.smooth_us += t.elapsed().as_secs_f64() * 1e6 / n;
            let t = Instant::now();
            let re = std::hint::black_box(planning::resmooth(
                grid,
                p,
                &pred,
                &poly.points,
                cfg.turn_radius_m,
                cfg.min_turn_radius_m,
                None,
            ));
            b.resmooth_us += t.elapsed().as_secs_f64() * 1e6 / n;
            if let (Some(re), Some(old)) = (re, p.trajectory.as_ref()) {
                b.all_legs += re.segments.len();
                b.kept_legs += re
                    .segments
                    .iter()
                    .filter(|s| old.segments.contains(s))
                    .count();
            }
        }
    }
    Ok(b)
}

/// The missions of the delta runs, shared with the child processes through a file.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct MissionFile {
    /// What the missions were drawn for; a file made for another set-up is not reused.
    setup: String,
    missions: Vec<Mission>,
}

/// `SERVICE_BENCH_NO_SHARE=1` turns off the sharing of work between the repairs of one map
/// change (`share_repairs = false`) in the offline fleet and in the planner process, to
/// measure what it saves.
fn no_share() -> bool {
    std::env::var_os("SERVICE_BENCH_NO_SHARE").is_some_and(|v| v == "1")
}

/// The planner settings of the delta runs: the defaults, with sharing as `no_share` says.
fn planner_config() -> PlannerConfig {
    PlannerConfig {
        share_repairs: !no_share(),
        ..PlannerConfig::default()
    }
}

fn setup_tag() -> String {
    format!(
        "city {MAP_W}x{MAP_H}@{CELL_M} seed 1, corridor {CORRIDOR_Y:?}, zone {ZONE:?}, \
         defaults {:?}",
        PlannerConfig::default()
    )
}

/// The maps of the delta runs, before and after the no-fly zone, and `M_diff` between them as
/// the planner gets it: the publisher's delta applied to its map.
fn delta_maps(grid: &RiskGrid) -> anyhow::Result<(VersionedMap, VersionedMap, DiffMap)> {
    let grid1 = with_zone(grid, ZONE)?;
    let delta =
        common::delta::delta_between(grid, &grid1, 1, 0)?.context("the zone changes no cell")?;
    let map0 = VersionedMap::new(grid.clone(), 1, 0);
    let mut map1 = map0.clone();
    let diff = map1.apply(&delta)?;
    if map1.grid != grid1 {
        bail!("the delta does not make the zone's map");
    }
    Ok((map0, map1, diff))
}

fn load_missions(path: &std::path::Path, n: usize) -> anyhow::Result<Vec<Mission>> {
    let text = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut f: MissionFile =
        serde_json::from_slice(&text).with_context(|| format!("parsing {}", path.display()))?;
    if f.setup != setup_tag() {
        bail!(
            "{} was made for another set-up ({:?}); delete it",
            path.display(),
            f.setup
        );
    }
    if f.missions.len() < n {
        bail!(
            "{} holds {} missions, {n} asked",
            path.display(),
            f.missions.len()
        );
    }
    f.missions.truncate(n);
    Ok(f.missions)
}

/// Child process: one Zenoh delta run (its own router, publisher and planner).
async fn child_delta(n: usize, file: &std::path::Path) -> anyhow::Result<serde_json::Value> {
    let grid = city_grid()?;
    let (_, map1, _) = delta_maps(&grid)?;
    let missions = load_missions(file, n)?;
    let port = free_port()?;
    let router = within("router session", net::open(net::loopback_router(port))).await??;
    let run = delta_level(port, &grid, &map1.grid, &missions, 100 + n as u64).await?;
    let _ = within("router close", router.close()).await;
    Ok(json!({
        "register_s": run.register_s,
        "first_update_ms": run.first_ms, "last_update_ms": run.last_ms,
        "last_update_from_event_ms": run.last_from_event_ms,
        "updated": run.updated, "reasons": run.reasons, "unexpected": run.unexpected,
        "unsafe_paths": run.unsafe_paths,
        "rss_per_uav_registered_bytes": run.rss_registered_per_uav,
        "rss_per_uav_repaired_bytes": run.rss_repaired_per_uav,
        "planner_cpu_ms": run.planner_cpu_ms, "bench_cpu_ms": run.bench_cpu_ms,
    }))
}

/// Child process: the offline fleet.
fn child_fleet(n: usize, file: &std::path::Path) -> anyhow::Result<serde_json::Value> {
    let grid = city_grid()?;
    let (map0, map1, diff) = delta_maps(&grid)?;
    let missions = load_missions(file, n)?;
    let off = offline_fleet(&planner_config(), &map0, &map1, &diff, &missions)?;
    Ok(json!({
        "offline_fleet_repair_ms": off.fleet_ms, "offline_fleet_updates": off.fleet_updates,
        "offline_rss_per_uav_held_bytes": off.fleet_rss_held_per_uav,
        "offline_rss_per_uav_repaired_bytes": off.fleet_rss_repaired_per_uav,
    }))
}

/// Runs this benchmark binary again with `args` and returns its `CHILD {json}` line.
fn run_child(args: &[String]) -> anyhow::Result<serde_json::Value> {
    let exe = std::env::current_exe().context("locating the benchmark binary")?;
    let out = std::process::Command::new(&exe)
        .arg("--bench")
        .args(args)
        .stderr(std::process::Stdio::inherit())
        .output()
        .with_context(|| format!("running {} {}", exe.display(), args.join(" ")))?;
    let text = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        bail!("child {} failed ({}): {text}", args.join(" "), out.status);
    }
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix("CHILD "))
        .with_context(|| format!("child {} printed no result: {text}", args.join(" ")))?;
    Ok(serde_json::from_str(line)?)
}

fn f(v: &serde_json::Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or(f64::NAN)
}

async fn part_delta(
    opts: &Opts,
    grid: &RiskGrid,
    rows: &mut Vec<serde_json::Value>,
) -> anyhow::Result<()> {
    let pcfg = PlannerConfig::default();
    let smooth = smooth_settings(&pcfg);
    let (map0, map1, diff) = delta_maps(grid)?;
    let uavs: Vec<usize> = if opts.quick {
        opts.uavs.iter().copied().filter(|&n| n <= 100).collect()
    } else {
        opts.uavs.clone()
    };
    let max_n = uavs.iter().copied().max().unwrap_or(0);
    if max_n == 0 {
        return Ok(());
    }
    let dir = tempfile::tempdir().context("temporary directory")?;
    let file = match &opts.missions {
        Some(p) => p.clone(),
        None => dir.path().join("missions.json"),
    };
    let cached = file.exists() && load_missions(&file, max_n).is_ok();
    let missions = if cached {
        println!("\ndelta: {max_n} corridor missions from {}", file.display());
        load_missions(&file, max_n)?
    } else {
        let t = Instant::now();
        let (missions, tried) = corridor_missions(&map0, &smooth, &diff, max_n)?;
        println!(
            "\ndelta: {max_n} corridor missions crossing the no-fly zone {ZONE:?} m ({} cells \
             raised) found among {tried} candidates in {:.1} s",
            diff.increased_count(),
            t.elapsed().as_secs_f64()
        );
        let body = MissionFile {
            setup: setup_tag(),
            missions,
        };
        std::fs::write(&file, serde_json::to_vec(&body)?)
            .with_context(|| format!("writing {}", file.display()))?;
        body.missions
    };
    let file_arg = file.display().to_string();
    println!(
        "\n| UAVs | register s | first ms | LAST ms | last from event ms | updated | reasons | \
         unexpected | unsafe | RSS/UAV registered KiB | RSS/UAV repaired KiB | offline fleet \
         ms | offline RSS/UAV held KiB | offline RSS/UAV repaired KiB | planner CPU ms | bench \
         CPU ms |"
    );
    println!("|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for &n in &uavs {
        // A failed Zenoh run (a stall, say) is reported and the offline part still runs.
        let mut row = match run_child(&["--child-delta".into(), n.to_string(), file_arg.clone()]) {
            Ok(r) => r,
            Err(e) => {
                println!("| {n} | FAILED: {} |", format!("{e:#}").replace('\n', " "));
                json!({ "failed": format!("{e:#}") })
            }
        };
        let off = run_child(&["--child-fleet".into(), n.to_string(), file_arg.clone()])?;
        if let (Some(r), Some(o)) = (row.as_object_mut(), off.as_object()) {
            r.extend(o.clone());
            r.insert("part".into(), json!("delta"));
            r.insert("uavs".into(), json!(n));
        }
        let reasons = row["reasons"]
            .as_object()
            .map(|m| {
                m.iter()
                    .map(|(k, v)| format!("{k} {v}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            })
            .unwrap_or_default();
        println!(
            "| {n} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {reasons} | {} | {} | {:.0} | {:.0} | \
             {:.1} | {:.0} | {:.0} | {:.1} | {:.1} |",
            f(&row, "register_s"),
            f(&row, "first_update_ms"),
            f(&row, "last_update_ms"),
            f(&row, "last_update_from_event_ms"),
            row["updated"],
            row["unexpected"],
            row["unsafe_paths"],
            f(&row, "rss_per_uav_registered_bytes") / 1024.0,
            f(&row, "rss_per_uav_repaired_bytes") / 1024.0,
            f(&row, "offline_fleet_repair_ms"),
            f(&row, "offline_rss_per_uav_held_bytes") / 1024.0,
            f(&row, "offline_rss_per_uav_repaired_bytes") / 1024.0,
            f(&row, "planner_cpu_ms"),
            f(&row, "bench_cpu_ms"),
        );
        rows.push(row);
    }
    let sample = &missions[..missions.len().min(200)];
    let b = breakdown(&pcfg, (&map0, &map1), &diff, sample)?;
    println!(
        "\none repair, mean over {} of these UAVs (offline): touch test {:.1} us (against a \
         change south of the corridor that reaches {} of them: {:.1} us), Borderland \
         with a fresh context {:.1} us, with a reused context {:.1} us, Dubins smoothing {:.1} \
         us (of the whole path) or {:.1} us (keeping the old curve outside the repaired \
         stretch: {} of {} legs kept as they were); RepairContext::memory_bytes after one \
         repair = {} KiB; a held path is {:.1} KiB as JSON",
        sample.len(),
        b.touch_us,
        b.touch_far_hits,
        b.touch_far_us,
        b.repair_fresh_us,
        b.repair_reused_us,
        b.smooth_us,
        b.resmooth_us,
        b.kept_legs,
        b.all_legs,
        b.ctx_bytes / 1024,
        b.path_json_bytes / 1024.0,
    );
    rows.push(json!({
        "part": "repair_breakdown", "uavs": sample.len(), "touch_us": b.touch_us,
        "touch_far_us": b.touch_far_us, "touch_far_hits": b.touch_far_hits,
        "borderland_fresh_ctx_us": b.repair_fresh_us,
        "borderland_reused_ctx_us": b.repair_reused_us, "smooth_us": b.smooth_us,
        "resmooth_us": b.resmooth_us, "resmooth_kept_legs": b.kept_legs,
        "resmooth_legs": b.all_legs,
        "repair_context_bytes": b.ctx_bytes, "held_path_json_bytes": b.path_json_bytes,
    }));
    Ok(())
}

// ---------------------------------------------------------------------------------------

async fn run(opts: Opts) -> anyhow::Result<()> {
    let port = free_port()?;
    let router = within("router session", net::open(net::loopback_router(port))).await??;
    let t = Instant::now();
    let grid = city_grid()?;
    println!(
        "service_bench on {}; map: built-in city {} x {} cells of {} m ({} no-fly), built in \
         {:.1} s; Zenoh router on tcp/127.0.0.1:{port}",
        machine(),
        grid.width(),
        grid.height(),
        grid.cell_size_m(),
        grid.no_fly_count(),
        t.elapsed().as_secs_f64()
    );
    let mut rows = Vec::new();
    if opts.rtt {
        part_rtt(&opts, port, &grid, &mut rows).await?;
    }
    if opts.delta {
        part_delta(&opts, &grid, &mut rows).await?;
    }
    let line = json!({
        "bench": "service_bench", "machine": machine(), "quick": opts.quick,
        "map": format!("city {MAP_W}x{MAP_H} @ {CELL_M} m"), "results": rows,
    });
    println!("\n{line}");
    let _ = within("router close", router.close()).await;
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if !args.iter().any(|a| a == "--bench") {
        println!(
            "service_bench: skipped (it takes minutes); run it with \
             `cargo bench -p planner-service --bench service_bench [-- --quick]`"
        );
        return ExitCode::SUCCESS;
    }
    let opts = match Opts::parse(&args) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("service_bench: {e:#}");
            return ExitCode::from(2);
        }
    };
    if std::env::var_os("RUST_LOG").is_none() {
        // Warnings and errors of the services only: per-update info lines would be timed.
        let _ = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::new("warn"))
            .with_writer(std::io::stderr)
            .try_init();
    } else {
        planner_service::init_tracing();
    }
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("service_bench: starting tokio: {e}");
            return ExitCode::FAILURE;
        }
    };
    let res = match opts.child.clone() {
        Some(Child::Delta(n, file)) => rt
            .block_on(child_delta(n, &file))
            .map(|v| println!("CHILD {v}")),
        Some(Child::Fleet(n, file)) => child_fleet(n, &file).map(|v| println!("CHILD {v}")),
        None => rt.block_on(run(opts)),
    };
    match res {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("service_bench: {e:#}");
            ExitCode::FAILURE
        }
    }
}
