//! `planner-service serve`: the planning service on Zenoh.
//!
//! Two tasks share the state (map sync + fleet, one `std::sync::Mutex`, never held across an
//! `.await`):
//! - the **map task** keeps the map in sync (subscribe to deltas and heartbeats first, then
//!   query the snapshot; see [`crate::mapsync`]) and, on every change, has the fleet repair
//!   the paths the change touches (on every core, `Fleet::on_map_change_with`), publishing
//!   each new revision to its UAV only, as soon as it is repaired;
//! - the **main loop** answers plan queries (each in its own task: planning runs on a
//!   blocking thread, at most `max_concurrent_plans` at once, within `plan_timeout_ms` from
//!   the query's arrival), records UAV states and tracks UAV liveliness.
//!
//! Nothing a peer sends can stop the service: undecodable payloads get a typed error reply
//! (queries) or are logged and dropped (samples), and a panic in planning code becomes an
//! `internal` error reply.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

use anyhow::Context;
use common::delta::{DiffMap, MapDelta, VersionedMap};
use common::search::Budget;
use common::wire::{
    self, ErrorCode, ErrorReply, Heartbeat, Keys, MapSnapshot, PathUpdate, PlanReply, PlanRequest,
    Role, SnapshotRequest, UavId, UavState, WireEncoding, WireMessage,
};
use tokio::sync::{Semaphore, mpsc, watch};
use tokio::task::JoinSet;
use zenoh::Session;
use zenoh::bytes::ZBytes;
use zenoh::qos::CongestionControl;
use zenoh::query::Query;
use zenoh::sample::{Sample, SampleKind};

use crate::config::{PlannerConfig, RepairKind, Settings};
use crate::fleet::{Clock, Fleet, FleetConfig};
use crate::mapsync::{DeltaOutcome, MapSync};
use crate::net::{self, ZenohArgs};
use crate::ownership::Transfer;
use crate::planning::{self, SmoothSettings};
use crate::share::{self, Continuation, Share};

/// Command-line flags of `planner-service serve` (they override the TOML file).
#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// Service configuration (TOML); see `PlannerConfig` for the fields.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Key prefix.
    #[arg(long)]
    pub prefix: Option<String>,
    /// Node id of the liveliness token.
    #[arg(long)]
    pub node_id: Option<String>,
    /// Repair method for held paths.
    #[arg(long, value_enum)]
    pub repair: Option<RepairKind>,
    /// Plans computed at the same time.
    #[arg(long)]
    pub max_concurrent_plans: Option<usize>,
    /// Time budget of one plan query, milliseconds.
    #[arg(long)]
    pub plan_timeout_ms: Option<u64>,
    /// Default Dubins turn radius, metres (0 = no smoothing).
    #[arg(long)]
    pub turn_radius_m: Option<f64>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

impl ServeArgs {
    /// Defaults < file < flags.
    pub fn planner_config(&self) -> anyhow::Result<PlannerConfig> {
        let mut c = match &self.config {
            Some(p) => PlannerConfig::from_file(p)?,
            None => PlannerConfig::default(),
        };
        if let Some(v) = &self.prefix {
            c.prefix = v.clone();
        }
        if let Some(v) = &self.node_id {
            c.node_id = Some(v.clone());
        }
        if let Some(v) = self.repair {
            c.repair_method = v;
        }
        if let Some(v) = self.max_concurrent_plans {
            c.max_concurrent_plans = v;
        }
        if let Some(v) = self.plan_timeout_ms {
            c.plan_timeout_ms = v;
        }
        if let Some(v) = self.turn_radius_m {
            c.turn_radius_m = v;
        }
        Ok(c)
    }
}

/// Entry point of `planner-service serve`: own runtime, Ctrl-C / SIGTERM -> shutdown.
pub fn run_blocking(args: ServeArgs) -> anyhow::Result<ExitCode> {
    let cfg = args.planner_config()?;
    cfg.validate().context("invalid planner configuration")?;
    let zcfg = args.zenoh.to_config()?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    rt.block_on(async move {
        let session = net::open(zcfg).await?;
        let shutdown = net::shutdown_on_signal();
        let res = run(session.clone(), cfg, shutdown).await;
        if let Err(e) = session.close().await {
            tracing::warn!("closing the Zenoh session: {e}");
        }
        res
    })?;
    Ok(ExitCode::SUCCESS)
}

/// Seconds since the service started.
#[derive(Debug, Clone, Copy)]
struct MonoClock(Instant);

impl Clock for MonoClock {
    fn now_s(&self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
}

#[derive(Debug)]
struct State {
    sync: MapSync,
    fleet: Fleet,
}

#[derive(Debug)]
struct Shared {
    session: Session,
    st: Settings,
    state: Mutex<State>,
    plan_slots: Semaphore,
    cancel: AtomicBool,
    clock: MonoClock,
    /// Fleet sharing between planners (set once, right after start-up).
    share: OnceLock<Share>,
}

impl Shared {
    /// The state lock. A panic in planning code must not take the service down with a
    /// poisoned lock: the state is still consistent (every update is all-or-nothing).
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
    fn keys(&self) -> &Keys {
        &self.st.keys
    }
}

/// Runs the planning service on `session` until `shutdown` turns true. The caller owns the
/// session (the one-process demo shares it) and closes it afterwards.
pub async fn run(
    session: Session,
    cfg: PlannerConfig,
    mut shutdown: watch::Receiver<bool>,
) -> anyhow::Result<()> {
    let st = cfg.validate().context("invalid planner configuration")?;
    let node_id = st
        .node_id
        .clone()
        .unwrap_or_else(|| net::node_id(Role::Planner, &session));
    let revision_base = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64 * 1000)
        .unwrap_or(0);
    let fleet_cfg = FleetConfig {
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
        // One repair thread per core (the planning slots wait for the state lock meanwhile).
        repair_threads: 0,
        share_repairs: st.share_repairs,
    };
    let shared = Arc::new(Shared {
        session: session.clone(),
        plan_slots: Semaphore::new(st.max_concurrent_plans),
        state: Mutex::new(State {
            sync: MapSync::new(),
            fleet: Fleet::new(fleet_cfg, revision_base),
        }),
        st,
        cancel: AtomicBool::new(false),
        clock: MonoClock(Instant::now()),
        share: OnceLock::new(),
    });
    let keys = shared.keys().clone();
    let z = |e: zenoh::Error| anyhow::anyhow!("{e}");

    // Subscribe before asking for the snapshot (see mapsync). One subscriber for deltas and
    // heartbeats keeps their relative order.
    let map_sub = session
        .declare_subscriber(format!("{}/riskmap/*", keys.prefix()))
        .await
        .map_err(z)?;
    let state_sub = session
        .declare_subscriber(keys.state_any())
        .await
        .map_err(z)?;
    let alive_sub = session
        .liveliness()
        .declare_subscriber(keys.alive_any(Role::Uav))
        .history(true)
        .await
        .map_err(z)?;
    let plan_q = session
        .declare_queryable(keys.plan_any())
        .await
        .map_err(z)?;
    let token = session
        .liveliness()
        .declare_token(keys.alive(Role::Planner, &node_id)?)
        .await
        .map_err(z)?;
    tracing::info!(node = %node_id, prefix = keys.prefix(), "planner service up");
    // Several planners share the fleet: only a UAV's owner answers it (crate::share).
    let status_sh = shared.clone();
    let (share, mut transfers) = Share::start(
        &session,
        &keys,
        &node_id,
        share::DEFAULT_HANDOFF_MS,
        Arc::new(move |serving: &[String]| status_json(&status_sh, serving)),
        shutdown.clone(),
    )
    .await?;
    let _ = shared.share.set(share.clone());

    let map_task = tokio::spawn(map_loop(shared.clone(), map_sub, shutdown.clone()));
    let mut tasks = JoinSet::new();
    let mut tick = tokio::time::interval(Duration::from_millis(250));
    loop {
        tokio::select! {
            _ = net::wait_shutdown(&mut shutdown) => break,
            q = plan_q.recv_async() => match q {
                // Another planner owns it: drop the query unanswered (that one answers).
                Ok(q) => if share.answers_query(&keys, q.key_expr().as_str()) {
                    tasks.spawn(handle_plan(shared.clone(), q));
                },
                Err(_) => break,
            },
            t = transfers.recv() => if let Some(t) = t {
                apply_transfer(&shared, &share, t).await;
            },
            s = state_sub.recv_async() => match s {
                Ok(s) => on_state_sample(&shared, &s),
                Err(_) => break,
            },
            s = alive_sub.recv_async() => match s {
                Ok(s) => on_alive_sample(&shared, &s),
                Err(_) => break,
            },
            _ = tick.tick() => {
                let now = shared.clock.now_s();
                let gone = shared.lock().fleet.expire(now);
                for id in gone {
                    tracing::info!(uav = %id, "forgot UAV (liveliness token gone)");
                }
                while tasks.try_join_next().is_some() {}
            }
        }
    }
    tracing::info!("planner service stopping");
    shared.cancel.store(true, Ordering::Relaxed);
    let _ = tokio::time::timeout(Duration::from_secs(3), async {
        while tasks.join_next().await.is_some() {}
    })
    .await;
    tasks.abort_all();
    let _ = tokio::time::timeout(Duration::from_secs(3), map_task).await;
    drop(token);
    drop(plan_q);
    Ok(())
}

// ---------------------------------------------------------------------------------------
// Map sync and repairs.
// ---------------------------------------------------------------------------------------

type SnapshotResult = Result<VersionedMap, String>;

async fn map_loop(
    shared: Arc<Shared>,
    map_sub: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<Sample>>,
    mut shutdown: watch::Receiver<bool>,
) {
    let keys = shared.keys().clone();
    let (delta_key, hb_key) = (keys.delta(), keys.heartbeat());
    let (snap_tx, mut snap_rx) = mpsc::channel::<SnapshotResult>(1);
    let mut fetching = false;
    let mut retry_at = tokio::time::Instant::now();
    let mut retry_tick = tokio::time::interval(Duration::from_millis(100));
    loop {
        let need = shared.lock().sync.needs_snapshot().map(str::to_string);
        if let Some(reason) = need
            && !fetching
            && tokio::time::Instant::now() >= retry_at
        {
            tracing::info!("fetching the map snapshot: {reason}");
            fetching = true;
            tokio::spawn(fetch_snapshot(shared.clone(), snap_tx.clone()));
        }
        tokio::select! {
            _ = net::wait_shutdown(&mut shutdown) => break,
            s = map_sub.recv_async() => {
                let Ok(s) = s else { break };
                let key = s.key_expr().as_str();
                if key == delta_key {
                    on_delta_sample(&shared, s).await;
                } else if key == hb_key {
                    match net::decode_sample::<Heartbeat>(&s) {
                        Ok(hb) => {
                            if let Some(reason) = shared.lock().sync.on_heartbeat(&hb) {
                                tracing::warn!("resync: {reason}");
                            }
                        }
                        Err(e) => tracing::warn!("dropped a heartbeat: {e}"),
                    }
                }
            }
            r = snap_rx.recv() => {
                fetching = false;
                match r {
                    Some(Ok(map)) => install_snapshot(&shared, map).await,
                    Some(Err(e)) => {
                        tracing::warn!("snapshot not available, retrying: {e}");
                        retry_at = tokio::time::Instant::now() + shared.st.resync_retry;
                    }
                    None => break,
                }
            }
            _ = retry_tick.tick() => {}
        }
    }
}

async fn fetch_snapshot(shared: Arc<Shared>, tx: mpsc::Sender<SnapshotResult>) {
    let key = shared.keys().snapshot();
    let res = async {
        let req =
            wire::encode(&SnapshotRequest {}, WireEncoding::Bincode).map_err(|e| e.to_string())?;
        let sample = net::query_sample(
            &shared.session,
            &key,
            req,
            net::zenoh_encoding(WireEncoding::Bincode),
            shared.st.snapshot_timeout,
        )
        .await
        .map_err(|e| e.to_string())?;
        // Decoding and validating a large map is CPU work.
        tokio::task::spawn_blocking(move || {
            let snap: MapSnapshot = net::decode_sample(&sample).map_err(|e| e.to_string())?;
            snap.into_map()
                .map_err(|e| format!("the snapshot is not a valid map: {e}"))
        })
        .await
        .map_err(|e| format!("snapshot decoding failed: {e}"))?
    }
    .await;
    let _ = tx.send(res).await;
}

async fn install_snapshot(shared: &Arc<Shared>, map: VersionedMap) {
    let sh = shared.clone();
    let (tx, rx) = mpsc::unbounded_channel();
    let work = tokio::task::spawn_blocking(move || {
        let mut emit = |u: PathUpdate, enc: WireEncoding| {
            let _ = tx.send((u, enc));
        };
        let mut st = sh.lock();
        let inst = st.sync.on_snapshot(map);
        let new = st.sync.map().cloned().expect("just installed");
        tracing::info!(
            epoch = new.epoch,
            version = new.version,
            replayed = inst.replayed,
            "map in sync ({} x {} cells)",
            new.grid.width(),
            new.grid.height()
        );
        if let Some(r) = &inst.still_behind {
            tracing::warn!("resync: {r}");
        }
        match inst.old {
            None => {}
            Some(old)
                if old.grid.width() == new.grid.width()
                    && old.grid.height() == new.grid.height()
                    && old.grid.cell_size_m() == new.grid.cell_size_m() =>
            {
                match DiffMap::between(&old.grid, &new.grid) {
                    Ok(diff) => st
                        .fleet
                        .on_map_change_with(&new, &diff, &sh.clock, &mut emit),
                    Err(_) => st.fleet.on_new_map_with(&new, &sh.clock, &mut emit),
                }
            }
            Some(_) => st.fleet.on_new_map_with(&new, &sh.clock, &mut emit),
        }
    });
    publish_stream(shared, rx).await;
    if let Err(e) = work.await {
        tracing::error!("installing the snapshot failed: {e}");
    }
}

async fn on_delta_sample(shared: &Arc<Shared>, s: Sample) {
    let sh = shared.clone();
    let (tx, rx) = mpsc::unbounded_channel();
    let work = tokio::task::spawn_blocking(move || {
        let d: MapDelta = match net::decode_sample(&s) {
            Ok(d) => d,
            Err(e) => {
                tracing::warn!("dropped a delta: {e}");
                return;
            }
        };
        let (base, version) = (d.base_version, d.version);
        let mut st = sh.lock();
        match st.sync.on_delta(d) {
            DeltaOutcome::Applied { diff } => {
                let map = st.sync.map().cloned().expect("a delta was applied");
                tracing::debug!(
                    version,
                    increased = diff.increased_count(),
                    "applied delta {base} -> {version}"
                );
                // Each repaired path goes out while the next ones are still being repaired.
                st.fleet
                    .on_map_change_with(&map, &diff, &sh.clock, &mut |u, enc| {
                        let _ = tx.send((u, enc));
                    });
            }
            DeltaOutcome::Resync { reason } => {
                tracing::warn!("resync: {reason}");
            }
            DeltaOutcome::Duplicate | DeltaOutcome::Buffered => {}
        }
    });
    publish_stream(shared, rx).await;
    if let Err(e) = work.await {
        tracing::error!("processing a delta failed: {e}");
    }
}

/// Publishes the updates a blocking repair sends, as they come, until it drops its sender.
async fn publish_stream(
    shared: &Arc<Shared>,
    mut rx: mpsc::UnboundedReceiver<(PathUpdate, WireEncoding)>,
) {
    while let Some((up, enc)) = rx.recv().await {
        publish_update(shared, &up, enc).await;
    }
}

async fn publish_updates(shared: &Arc<Shared>, updates: Vec<(PathUpdate, WireEncoding)>) {
    for (up, enc) in updates {
        publish_update(shared, &up, enc).await;
    }
}

async fn publish_update(shared: &Arc<Shared>, up: &PathUpdate, enc: WireEncoding) {
    let key = shared.keys().path(&up.uav_id);
    tracing::info!(
        uav = %up.uav_id,
        revision = up.revision,
        reason = ?up.reason,
        map_version = up.map_version,
        "publishing path"
    );
    let bytes = match wire::encode(up, enc) {
        Ok(mut b) => {
            // Remembered until the UAV's next update: no spare capacity kept with it.
            b.shrink_to_fit();
            ZBytes::from(b)
        }
        Err(e) => {
            tracing::error!("lost path update for {}: {e}", up.uav_id);
            return;
        }
    };
    let put = net::put_bytes(
        &shared.session,
        &key,
        bytes.clone(),
        enc,
        CongestionControl::Block,
        PathUpdate::KIND,
    )
    .await;
    match put {
        // Only an update that went out is offered to the other planners.
        Ok(()) => {
            if let Some(share) = shared.share.get() {
                share.published(&up.uav_id, up.revision, enc, bytes);
            }
        }
        Err(e) => tracing::error!("lost path update for {}: {e:#}", up.uav_id),
    }
    // In a burst of updates (one delta across many paths), the worker's other tasks (plan
    // queries, the sharing task) get a turn between two puts.
    tokio::task::yield_now().await;
}

// ---------------------------------------------------------------------------------------
// UAV states and liveliness.
// ---------------------------------------------------------------------------------------

fn on_state_sample(shared: &Shared, s: &Sample) {
    let key = s.key_expr().as_str();
    let id = match shared.keys().uav_of(key, "state") {
        Ok(id) => id,
        Err(e) => {
            tracing::debug!("dropped a state: {e}");
            return;
        }
    };
    match net::decode_sample::<UavState>(s) {
        Ok(state) if state.uav_id == id => {
            let now = shared.clock.now_s();
            shared.lock().fleet.on_state(state, now);
        }
        Ok(state) => tracing::warn!(
            "dropped a state: body says uav {} but it came on {key}",
            state.uav_id
        ),
        Err(e) => tracing::warn!("dropped a state on {key}: {e}"),
    }
}

fn on_alive_sample(shared: &Shared, s: &Sample) {
    let Ok(id) = shared
        .keys()
        .alive_id_of(s.key_expr().as_str(), Role::Uav)
        .and_then(UavId::new)
    else {
        return;
    };
    let now = shared.clock.now_s();
    let mut st = shared.lock();
    match s.kind() {
        SampleKind::Put => st.fleet.on_alive(&id),
        SampleKind::Delete => {
            tracing::info!(uav = %id, "liveliness token gone");
            st.fleet.on_gone(&id, now);
        }
    }
}

// ---------------------------------------------------------------------------------------
// Plan queries.
// ---------------------------------------------------------------------------------------

async fn handle_plan(shared: Arc<Shared>, q: Query) {
    let arrived = Instant::now();
    let (reply, update) = match plan_query(&shared, &q, arrived).await {
        Ok((reply, update, enc)) => (Ok((reply, enc)), Some((update, enc))),
        Err((e, enc)) => (Err((e, enc)), None),
    };
    let sent = match &reply {
        Ok((r, enc)) => net::reply_msg(&q, r, *enc).await,
        Err((e, enc)) => {
            tracing::debug!(key = %q.key_expr(), "plan query refused: {e}");
            net::reply_error(&q, e, *enc).await
        }
    };
    if let Err(e) = sent {
        tracing::warn!("{e:#}");
    }
    // Dropping the query tells the client there are no more replies.
    drop(q);
    if let Some(u) = update {
        publish_updates(&shared, vec![u]).await;
    }
}

type PlanOk = (PlanReply, PathUpdate, WireEncoding);

async fn plan_query(
    shared: &Arc<Shared>,
    q: &Query,
    arrived: Instant,
) -> Result<PlanOk, (ErrorReply, WireEncoding)> {
    let deadline = arrived + shared.st.plan_timeout;
    let (req, enc) = net::decode_query::<PlanRequest>(q).map_err(|(e, enc)| (e.to_reply(), enc))?;
    let fail = |code: ErrorCode, msg: String| {
        (
            ErrorReply::new(code, msg).with_request_id(req.request_id),
            enc,
        )
    };
    let key_id = shared
        .keys()
        .uav_of(q.key_expr().as_str(), "plan")
        .map_err(|e| fail(ErrorCode::InvalidRequest, e.to_string()))?;
    if req.uav_id != key_id {
        return Err(fail(
            ErrorCode::InvalidRequest,
            format!(
                "uav_id {:?} in the request does not match the key's UAV {:?}",
                req.uav_id.as_str(),
                key_id.as_str()
            ),
        ));
    }
    let mut map = shared.lock().sync.map().cloned().ok_or_else(|| {
        fail(
            ErrorCode::NoMap,
            "the planner has no risk-map yet (waiting for the publisher's snapshot)".into(),
        )
    })?;
    let _permit = match tokio::time::timeout_at(deadline.into(), shared.plan_slots.acquire()).await
    {
        Ok(Ok(p)) => p,
        Ok(Err(_)) => return Err(fail(ErrorCode::Unavailable, "shutting down".into())),
        Err(_) => {
            return Err(fail(
                ErrorCode::Timeout,
                format!(
                    "all {} planning slots stayed busy for the whole budget of {} ms",
                    shared.st.max_concurrent_plans,
                    shared.st.plan_timeout.as_millis()
                ),
            ));
        }
    };
    // A map change while planning: re-plan on the new map when it raised the risk along the
    // new path (a bounded number of times; the deadline bounds it anyway).
    for _attempt in 0..4 {
        let (path, goal_cell) = plan_blocking(shared, map.clone(), req.clone(), deadline, arrived)
            .await
            .map_err(|e| (e, enc))?;
        let mut st = shared.lock();
        let Some(cur) = st.sync.map().cloned() else {
            return Err(fail(
                ErrorCode::NoMap,
                "the map is being resynchronised".into(),
            ));
        };
        let same = cur.epoch == map.epoch && cur.version == map.version;
        if !same && planning::risk_increased_along(&map, &cur, &path) {
            drop(st);
            map = cur;
            continue;
        }
        let update = st
            .fleet
            .hold(
                &req.uav_id,
                &cur,
                req.goal,
                goal_cell,
                req.options,
                path.clone(),
                enc,
            )
            .map_err(|e| fail(ErrorCode::Unavailable, e.to_string()))?;
        // Ownership moved while we planned: still answer (the query was ours when it
        // arrived) but do not keep the UAV; its new owner continues from this path.
        if shared
            .share
            .get()
            .is_some_and(|s| !s.may_serve(req.uav_id.as_str()))
        {
            st.fleet.forget(&req.uav_id);
        }
        drop(st);
        let reply = PlanReply {
            uav_id: req.uav_id.clone(),
            request_id: req.request_id,
            revision: update.revision,
            map_epoch: cur.epoch,
            map_version: cur.version,
            algorithm: req.options.algorithm,
            path,
        };
        return Ok((reply, update, enc));
    }
    Err(fail(
        ErrorCode::Timeout,
        "the map kept changing along the path while planning".into(),
    ))
}

async fn plan_blocking(
    shared: &Arc<Shared>,
    map: Arc<VersionedMap>,
    req: PlanRequest,
    deadline: Instant,
    arrived: Instant,
) -> Result<(common::wire::PlannedPath, common::grid::Cell), ErrorReply> {
    let sh = shared.clone();
    let request_id = req.request_id;
    let res = tokio::task::spawn_blocking(move || {
        let stop = || Instant::now() >= deadline || sh.cancel.load(Ordering::Relaxed);
        let budget = Budget {
            max_expansions: sh.st.max_expansions,
            check_every: 1024,
            should_stop: Some(&stop),
        };
        let smooth = SmoothSettings {
            default_turn_radius_m: sh.st.turn_radius_m,
            min_turn_radius_m: sh.st.min_turn_radius_m,
        };
        let elapsed = || arrived.elapsed().as_secs_f64() * 1000.0;
        planning::plan_request(&map, &req, &smooth, &budget, &elapsed)
    })
    .await;
    match res {
        Ok(Ok(x)) => Ok(x),
        Ok(Err(mut e)) => {
            // A stop before the deadline is a shutdown; at the deadline it is a timeout.
            if e.code == ErrorCode::Cancelled && !shared.cancel.load(Ordering::Relaxed) {
                e.code = ErrorCode::Timeout;
                e.message = format!(
                    "plan budget of {} ms exhausted ({})",
                    shared.st.plan_timeout.as_millis(),
                    e.message
                );
            }
            Err(e)
        }
        Err(join) => {
            tracing::error!("planning panicked: {join}");
            Err(ErrorReply::new(
                ErrorCode::Internal,
                format!("planning failed unexpectedly: {join}"),
            )
            .with_request_id(request_id))
        }
    }
}

// ---------------------------------------------------------------------------------------
// Fleet sharing between planners.
// ---------------------------------------------------------------------------------------

/// What this planner adds to its status reply.
fn status_json(shared: &Shared, serving: &[String]) -> serde_json::Value {
    let st = shared.lock();
    let map = st.sync.map();
    let held: serde_json::Map<String, serde_json::Value> = serving
        .iter()
        .filter_map(|id| {
            let uid = UavId::new(id.as_str()).ok()?;
            let h = st.fleet.held(&uid)?;
            Some((id.clone(), serde_json::json!(h.revision)))
        })
        .collect();
    serde_json::json!({
        "map_epoch": map.map(|m| m.epoch),
        "map_version": map.map(|m| m.version),
        "held_revisions": held,
        "uavs_tracked": st.fleet.len(),
    })
}

/// Drops the UAVs this planner lost and continues the ones it gained from their last path.
async fn apply_transfer(shared: &Arc<Shared>, share: &Share, t: Transfer) {
    let mut publish = Vec::new();
    let mut replan = Vec::new();
    {
        let mut st = shared.lock();
        for id in &t.lost {
            let Ok(id) = UavId::new(id.as_str()) else {
                continue;
            };
            // Still ours by the hashing: the UAV's token is gone, not its owner. Keep it for
            // the grace period (Fleet::expire), so a short link loss does not drop its path.
            if share.may_serve(id.as_str()) {
                continue;
            }
            if st.fleet.forget(&id) {
                tracing::info!(uav = %id, "handed the UAV over to another planner");
            }
        }
        let map = st.sync.map().cloned();
        for id in &t.gained {
            let Ok(uid) = UavId::new(id.as_str()) else {
                continue;
            };
            // Back within its grace period: we still hold its path.
            if st.fleet.held(&uid).is_some() {
                continue;
            }
            let Some(rem) = share.last_path(&uid) else {
                continue;
            };
            let Some(map) = &map else {
                tracing::warn!(uav = %uid, "cannot take the UAV over before the first map");
                continue;
            };
            match share::continue_uav(&mut st.fleet, map, &rem) {
                Continuation::Publish(u, enc) => {
                    tracing::info!(uav = %uid, from = rem.update.revision, revision = u.revision,
                        "took the UAV over, continuing its last path");
                    publish.push((*u, enc));
                }
                Continuation::Replan(req, enc) => replan.push((req, enc)),
                Continuation::Nothing => {}
            }
        }
    }
    publish_updates(shared, publish).await;
    for (req, enc) in replan {
        tokio::spawn(replan_taken_over(shared.clone(), req, enc));
    }
}

/// A UAV taken over whose last path is no longer clear on the current map: plan again from
/// where it is to the same goal.
async fn replan_taken_over(shared: Arc<Shared>, req: PlanRequest, enc: WireEncoding) {
    let arrived = Instant::now();
    let Some(map) = shared.lock().sync.map().cloned() else {
        return;
    };
    let deadline = arrived + shared.st.plan_timeout;
    let res = plan_blocking(&shared, map.clone(), req.clone(), deadline, arrived).await;
    let update = match res {
        Ok((path, goal_cell)) => {
            let mut st = shared.lock();
            if !shared
                .share
                .get()
                .is_none_or(|s| s.may_serve(req.uav_id.as_str()))
            {
                return;
            }
            st.fleet
                .hold(
                    &req.uav_id,
                    &map,
                    req.goal,
                    goal_cell,
                    req.options,
                    path,
                    enc,
                )
                .ok()
        }
        Err(e) => {
            tracing::warn!(uav = %req.uav_id, "re-plan after take-over failed: {}", e.message);
            None
        }
    };
    if let Some(u) = update {
        tracing::info!(uav = %req.uav_id, revision = u.revision,
            "took the UAV over, its last path was blocked: re-planned");
        publish_updates(&shared, vec![(u, enc)]).await;
    }
}
