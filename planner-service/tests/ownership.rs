//! Two planners share a fleet over a real Zenoh router on loopback (one process, separate
//! client sessions, multicast off, explicit endpoints, every wait under a timeout):
//! - every plan query gets exactly one answer, from the UAV's rendezvous owner;
//! - when a planner leaves, the other one takes its UAVs over within 2 s, continuing from each
//!   UAV's last published path with a higher revision;
//! - when it comes back, it takes its share back the same way.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::delta::VersionedMap;
use common::grid::RiskGrid;
use common::smooth::Pose;
use common::wire::{
    self, Goal, Heartbeat, Keys, MapSnapshot, PathUpdate, PlanReply, PlanRequest, RequestOptions,
    Role, UavId, WireEncoding,
};
use planner_service::config::PlannerConfig;
use planner_service::{net, ownership, serve};
use tokio::sync::watch;
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::{Config, Session};

const PORT: u16 = 17641;
const STEP: Duration = Duration::from_millis(50);

fn router_config() -> Config {
    let mut c = Config::default();
    for (k, v) in [
        ("mode", r#""router""#.to_string()),
        ("listen/endpoints", format!(r#"["tcp/127.0.0.1:{PORT}"]"#)),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
    ] {
        c.insert_json5(k, &v).unwrap();
    }
    c
}

fn client_config() -> Config {
    let mut c = Config::default();
    for (k, v) in [
        ("mode", r#""client""#.to_string()),
        ("connect/endpoints", format!(r#"["tcp/127.0.0.1:{PORT}"]"#)),
        ("scouting/multicast/enabled", "false".into()),
    ] {
        c.insert_json5(k, &v).unwrap();
    }
    c
}

async fn open(c: Config) -> Session {
    tokio::time::timeout(Duration::from_secs(10), zenoh::open(c))
        .await
        .expect("open timed out")
        .expect("open failed")
}

/// Polls `f` every 50 ms until it returns `Some`, or panics after `within`.
async fn eventually<T, F, Fut>(what: &str, within: Duration, mut f: F) -> T
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Option<T>>,
{
    let deadline = Instant::now() + within;
    loop {
        if let Some(v) = f().await {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        tokio::time::sleep(STEP).await;
    }
}

/// A stand-in for the risk-map publisher: a uniform 40 x 40 map (10 m cells), snapshot and
/// heartbeat only.
async fn fake_publisher(session: &Session, keys: &Keys) -> tokio::task::JoinHandle<()> {
    let map = VersionedMap::new(RiskGrid::uniform(40, 40, 10.0, 0.1).unwrap(), 1, 1);
    let snapshot = wire::encode(&MapSnapshot::from_map(&map), WireEncoding::Bincode).unwrap();
    let qbl = session.declare_queryable(keys.snapshot()).await.unwrap();
    let s = session.clone();
    let hb_key = keys.heartbeat();
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_millis(500));
        loop {
            tokio::select! {
                q = qbl.recv_async() => {
                    let Ok(q) = q else { break };
                    let _ = q
                        .reply(q.key_expr().clone(), snapshot.clone())
                        .encoding(net::zenoh_encoding(WireEncoding::Bincode))
                        .await;
                }
                _ = tick.tick() => {
                    let hb = Heartbeat { epoch: 1, version: 1, publisher: "fake".into(), period_ms: 500 };
                    let _ = net::put_msg(&s, &hb_key, &hb, WireEncoding::Bincode,
                        zenoh::qos::CongestionControl::Block).await;
                }
            }
        }
    })
}

struct Planner {
    session: Session,
    stop: watch::Sender<bool>,
    task: tokio::task::JoinHandle<anyhow::Result<()>>,
}

async fn start_planner(id: &str) -> Planner {
    let session = open(client_config()).await;
    let (stop, rx) = watch::channel(false);
    let cfg = PlannerConfig {
        node_id: Some(id.to_string()),
        ..PlannerConfig::default()
    };
    let task = tokio::spawn(serve::run(session.clone(), cfg, rx));
    Planner {
        session,
        stop,
        task,
    }
}

async fn stop_planner(p: Planner) {
    let _ = p.stop.send(true);
    let _ = tokio::time::timeout(Duration::from_secs(10), p.task).await;
    let _ = p.session.close().await;
}

async fn status(session: &Session, planner: &str) -> Option<serde_json::Value> {
    let replies = session
        .get(format!("riskplan/planner/{planner}/status"))
        .timeout(Duration::from_secs(2))
        .await
        .ok()?;
    let r = replies.recv_async().await.ok()?;
    let s = r.result().ok()?;
    serde_json::from_slice(&s.payload().to_bytes()).ok()
}

fn serving(st: &serde_json::Value) -> Vec<String> {
    st["serving"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|v| v.as_str().map(String::from))
                .collect()
        })
        .unwrap_or_default()
}

/// Every OK answer to one plan query (all queryables asked, no consolidation).
async fn plan(session: &Session, keys: &Keys, uav: &str, i: usize) -> Vec<PlanReply> {
    let id = UavId::new(uav).unwrap();
    let y = 20.0 + 35.0 * i as f64;
    let req = PlanRequest {
        uav_id: id.clone(),
        request_id: i as u64,
        start: Pose {
            x_m: 15.0,
            y_m: y,
            heading_rad: 0.0,
        },
        goal: Goal {
            x_m: 385.0,
            y_m: 395.0 - y,
            heading_rad: None,
        },
        options: RequestOptions::default(),
    };
    let replies = session
        .get(keys.plan(&id))
        .payload(wire::encode(&req, WireEncoding::Bincode).unwrap())
        .encoding(net::zenoh_encoding(WireEncoding::Bincode))
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(Duration::from_secs(8))
        .await
        .unwrap();
    let mut out = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        match r.result() {
            Ok(s) => out.push(net::decode_sample::<PlanReply>(s).expect("a plan reply")),
            Err(e) => eprintln!(
                "{uav}: error reply {}",
                String::from_utf8_lossy(&e.payload().to_bytes())
            ),
        }
    }
    out
}

type Paths = Arc<Mutex<BTreeMap<String, Vec<(Instant, PathUpdate)>>>>;

fn latest(paths: &Paths, uav: &str) -> Option<(Instant, PathUpdate)> {
    paths
        .lock()
        .unwrap()
        .get(uav)
        .and_then(|v| v.last().cloned())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn planners_share_the_fleet_and_take_over() {
    planner_service::init_tracing();
    let keys = Keys::default();
    let _router = open(router_config()).await;
    let publisher = open(client_config()).await;
    let _pub_task = fake_publisher(&publisher, &keys).await;

    let a = start_planner("planner-a").await;
    let fleet = open(client_config()).await;
    eventually(
        "planner-a to hold the map",
        Duration::from_secs(20),
        || async {
            status(&fleet, "planner-a")
                .await
                .filter(|s| s["map_version"] == 1)
        },
    )
    .await;
    let b = start_planner("planner-b").await;
    eventually(
        "both planners to see each other",
        Duration::from_secs(20),
        || async {
            let sa = status(&fleet, "planner-a").await?;
            let sb = status(&fleet, "planner-b").await?;
            (sa["planners"].as_array()?.len() == 2
                && sb["planners"].as_array()?.len() == 2
                && sb["map_version"] == 1)
                .then_some(())
        },
    )
    .await;

    // Six UAVs, three owned by each planner under rendezvous hashing.
    let owner = |u: &str| ownership::owner_among(u, ["planner-a", "planner-b"]).unwrap();
    let pick = |p: &str| -> Vec<String> {
        let mut v: Vec<String> = (1..100)
            .map(|i| format!("uav-{i}"))
            .filter(|u| owner(u) == p)
            .take(3)
            .collect();
        v.sort();
        v
    };
    let (of_a, of_b) = (pick("planner-a"), pick("planner-b"));
    let uavs: Vec<String> = of_a.iter().chain(&of_b).cloned().collect();

    let mut tokens = Vec::new();
    for u in &uavs {
        tokens.push(
            fleet
                .liveliness()
                .declare_token(keys.alive(Role::Uav, u).unwrap())
                .await
                .unwrap(),
        );
    }
    let paths: Paths = Arc::default();
    let sub = fleet.declare_subscriber(keys.path_any()).await.unwrap();
    {
        let paths = paths.clone();
        tokio::spawn(async move {
            while let Ok(s) = sub.recv_async().await {
                if let Ok(u) = net::decode_sample::<PathUpdate>(&s) {
                    paths
                        .lock()
                        .unwrap()
                        .entry(u.uav_id.to_string())
                        .or_default()
                        .push((Instant::now(), u));
                }
            }
        });
    }

    // Exactly one answer per query. Zero answers are possible only inside a hand-off window
    // (planner-b just arrived): retry those; two answers never.
    let mut planned: BTreeMap<String, u64> = BTreeMap::new();
    for (i, u) in uavs.iter().enumerate() {
        let reply = eventually(
            &format!("a plan for {u}"),
            Duration::from_secs(10),
            || async {
                let r = plan(&fleet, &keys, u, i).await;
                assert!(r.len() <= 1, "{u} got {} answers to one query", r.len());
                r.into_iter().next()
            },
        )
        .await;
        assert_eq!(reply.uav_id.as_str(), u);
        planned.insert(u.to_string(), reply.revision);
        eventually(
            &format!("the path of {u}"),
            Duration::from_secs(5),
            || async { latest(&paths, u).filter(|(_, p)| p.revision == reply.revision) },
        )
        .await;
    }
    let st_a = status(&fleet, "planner-a").await.unwrap();
    let st_b = status(&fleet, "planner-b").await.unwrap();
    assert_eq!(serving(&st_a), of_a);
    assert_eq!(serving(&st_b), of_b);
    // Both remember every UAV's last path: their own as put, the other's as heard.
    let remembers = |st: &serde_json::Value, u: &str| {
        st["last_revisions"][u].as_u64() == planned.get(u).copied()
    };
    for name in ["planner-a", "planner-b"] {
        eventually(
            &format!("{name} remembering every UAV's last path"),
            Duration::from_secs(5),
            || async {
                let st = status(&fleet, name).await?;
                uavs.iter().all(|u| remembers(&st, u)).then_some(())
            },
        )
        .await;
    }

    // planner-a leaves: planner-b continues each of its UAVs' last path, revision bumped.
    let before: BTreeMap<String, PathUpdate> = of_a
        .iter()
        .map(|u| (u.clone(), latest(&paths, u).unwrap().1))
        .collect();
    let t0 = Instant::now();
    stop_planner(a).await;
    let mut worst = Duration::ZERO;
    for u in &of_a {
        let old = &before[u];
        let (at, new) = eventually(
            &format!("take-over of {u}"),
            Duration::from_secs(5),
            || async { latest(&paths, u).filter(|(_, p)| p.revision > old.revision) },
        )
        .await;
        assert_eq!(
            new.path.waypoints, old.path.waypoints,
            "{u} did not continue its path"
        );
        assert_eq!(new.path.cells, old.path.cells);
        worst = worst.max(at.duration_since(t0));
    }
    assert!(worst < Duration::from_secs(2), "take-over took {worst:?}");
    eprintln!("take-over of {} UAVs within {worst:?}", of_a.len());
    let st_b = status(&fleet, "planner-b").await.unwrap();
    let mut all = uavs.clone();
    all.sort();
    assert_eq!(serving(&st_b), all);
    let i = uavs.iter().position(|u| *u == of_a[0]).unwrap();
    assert_eq!(plan(&fleet, &keys, &of_a[0], i).await.len(), 1);

    // planner-a comes back: after the hand-off delay it serves its share again, continuing
    // from planner-b's last path of each UAV, and planner-b stops serving those UAVs.
    let st_b = status(&fleet, "planner-b").await.unwrap();
    let held_by_b: BTreeMap<String, u64> = of_a
        .iter()
        .map(|u| {
            (
                u.clone(),
                st_b["held_revisions"][u.as_str()].as_u64().unwrap(),
            )
        })
        .collect();
    let a = start_planner("planner-a").await;
    eventually(
        "planner-a to serve its share again",
        Duration::from_secs(20),
        || async {
            let sa = status(&fleet, "planner-a").await?;
            (serving(&sa) == of_a).then_some(())
        },
    )
    .await;
    for u in &of_a {
        let (_, new) = eventually(
            &format!("hand-back of {u}"),
            Duration::from_secs(5),
            || async { latest(&paths, u).filter(|(_, p)| p.revision > held_by_b[u]) },
        )
        .await;
        assert_eq!(new.path.waypoints, before[u].path.waypoints);
    }
    eventually(
        "planner-b to serve its own share only",
        Duration::from_secs(5),
        || async {
            let sb = status(&fleet, "planner-b").await?;
            (serving(&sb) == of_b).then_some(())
        },
    )
    .await;
    for (i, u) in uavs.iter().enumerate() {
        let n = plan(&fleet, &keys, u, i).await.len();
        assert_eq!(n, 1, "{u} got {n} answers after the hand-back");
    }

    drop(tokens);
    stop_planner(a).await;
    stop_planner(b).await;
}
