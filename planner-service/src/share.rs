//! Several planners sharing one fleet: the Zenoh side of [`crate::ownership`].
//!
//! A [`Share`] runs one task next to the planner's serve loop. It
//! - watches the planners' liveliness tokens (`<prefix>/alive/planner/*`) and keeps the
//!   rendezvous-hashing membership up to date;
//! - remembers every UAV's last published path (`<prefix>/uav/*/path`, the planner's own puts
//!   included), so that a planner taking a UAV over continues from that path instead of
//!   planning from scratch; it answers queries on the same keys from that memory, and a
//!   starting planner asks the others, since it cannot have heard what was put before it
//!   subscribed;
//! - watches the UAVs' tokens, because only live UAVs are taken over;
//! - serves this planner's status on `<prefix>/planner/<id>/status` (JSON), which is how the
//!   fault tests see each planner's map version and the UAVs it serves;
//! - and reconciles every 100 ms and whenever the membership changes (a planner's or a UAV's
//!   token, a UAV's first path): the UAVs this planner must start or stop serving are sent to
//!   the serve loop as a [`Transfer`]. A newer path of a UAV already known changes nothing
//!   there, so a burst of updates (one delta across many paths) does not walk the fleet once
//!   per update.
//!
//! The serve loop asks [`Share::may_serve`] before answering a plan query: the planners all
//! declare the same wildcard queryable (not `complete`, so the router forwards a query to
//! every one of them) and only the owner replies, so a UAV gets exactly one answer.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use anyhow::anyhow;
use common::delta::VersionedMap;
use common::wire::{
    self, Goal, Keys, PathUpdate, PlanRequest, PlannedPath, RequestOptions, Role, UavId, UavMode,
    WireEncoding,
};
use serde_json::{Value, json};
use tokio::sync::{Notify, mpsc, watch};
use zenoh::Session;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::key_expr::KeyExpr;
use zenoh::query::{ConsolidationMode, Query, QueryTarget};
use zenoh::sample::{Locality, Sample, SampleKind};

use crate::fleet::Fleet;
use crate::net;
use crate::ownership::{Ownership, Transfer};
use crate::planning;

/// Default hand-off delay: how long a planner waits before serving a UAV that a still-live
/// planner owned (liveliness changes cross the router in milliseconds; this leaves a wide
/// margin while keeping a join's take-over well under a second).
pub const DEFAULT_HANDOFF_MS: u64 = 500;

/// After a membership change, how long a planner waits before serving UAVs it did not serve:
/// a router restart makes every token vanish and come back within milliseconds, and no planner
/// should grab the others' UAVs in between. Take-over after a planner leaves is this plus at
/// most one reconciliation tick.
pub const SETTLE_MS: u64 = 300;

/// How often ownership is reconciled (bounds the take-over latency after a planner leaves).
const RECONCILE_EVERY: Duration = Duration::from_millis(100);

/// A UAV whose token has been gone this long is forgotten (its last path with it).
const FORGET_AFTER_MS: u64 = 60_000;

/// A UAV's last published path: as put by this planner, or as heard from another on the
/// UAV's path key.
#[derive(Debug, Clone)]
pub struct Remembered {
    pub update: PathUpdate,
    /// The encoding it was published in (the UAV's own encoding: the new owner keeps it).
    pub encoding: WireEncoding,
}

/// What the status reply adds from the serve loop's state (map, held paths), given the UAVs
/// this planner serves. Called without the share's lock held.
pub type StatusFn = Arc<dyn Fn(&[String]) -> Value + Send + Sync>;

/// A UAV's last published path: its revision (read from the head of the payload, or given
/// by this planner when it is ours) and the payload itself, decoded in full only when the UAV
/// is taken over. Ours is the put's own buffer, shared; a heard one is copied out of the
/// receive buffer (a slice of it would keep the whole pooled buffer, up to 64 KiB, alive).
#[derive(Debug)]
struct Stored {
    revision: u64,
    encoding: WireEncoding,
    bytes: ZBytes,
}

/// The first fields of a path update's body.
#[derive(Debug, serde::Deserialize)]
struct PathHead {
    uav_id: UavId,
    revision: u64,
}

#[derive(Debug)]
struct Inner {
    own: Ownership,
    last: BTreeMap<UavId, Stored>,
    alive_uavs: BTreeSet<String>,
    /// Since when (ms) each UAV with a remembered path has had no token.
    gone_since: BTreeMap<String, u64>,
}

/// Handle of the sharing task (cheap to clone).
#[derive(Clone)]
pub struct Share {
    inner: Arc<Mutex<Inner>>,
    start: Instant,
    me: String,
    /// Woken by [`Share::published`] when one of our UAVs gets its first remembered path:
    /// the membership changed, and the task reconciles at once, as for a remote one.
    first_path: Arc<Notify>,
}

impl std::fmt::Debug for Share {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Share").field("me", &self.me).finish()
    }
}

fn zerr(e: zenoh::Error) -> anyhow::Error {
    anyhow!("{e}")
}

impl Share {
    /// Starts sharing: learns the live planners (a liveliness query, so that a starting
    /// planner does not believe it is alone), then spawns the task. Transfers arrive on the
    /// returned channel; the task ends when `shutdown` turns true.
    pub async fn start(
        session: &Session,
        keys: &Keys,
        me: &str,
        handoff_ms: u64,
        status: StatusFn,
        shutdown: watch::Receiver<bool>,
    ) -> anyhow::Result<(Share, mpsc::UnboundedReceiver<Transfer>)> {
        let planners_key = keys.alive_any(Role::Planner);
        // Subscribe first, query second: a planner that appears in between is seen by one
        // of the two (both are idempotent).
        let planner_sub = session
            .liveliness()
            .declare_subscriber(&planners_key)
            .await
            .map_err(zerr)?;
        let uav_sub = session
            .liveliness()
            .declare_subscriber(keys.alive_any(Role::Uav))
            .history(true)
            .await
            .map_err(zerr)?;
        // The other planners' paths only: ours are remembered once they are put
        // (`Share::published`), without a trip through the session and a copy.
        let path_sub = session
            .declare_subscriber(keys.path_any())
            .allowed_origin(Locality::Remote)
            .await
            .map_err(zerr)?;
        let status_q = session
            .declare_queryable(status_key(keys, me))
            .await
            .map_err(zerr)?;
        // Remote queries only: our own start-up fetch below must not wait for ourselves.
        let paths_q = session
            .declare_queryable(keys.path_any())
            .allowed_origin(Locality::Remote)
            .await
            .map_err(zerr)?;
        let mut others = Vec::new();
        let replies = session
            .liveliness()
            .get(&planners_key)
            .timeout(Duration::from_secs(2))
            .await
            .map_err(zerr)?;
        while let Ok(r) = replies.recv_async().await {
            if let Ok(s) = r.result()
                && let Ok(id) = keys.alive_id_of(s.key_expr().as_str(), Role::Planner)
            {
                others.push(id);
            }
        }
        others.sort();
        others.dedup();
        others.retain(|o| o != me);
        let start = Instant::now();
        let share = Share {
            inner: Arc::new(Mutex::new(Inner {
                own: Ownership::new(me, others.iter().cloned(), handoff_ms, 0)
                    .with_settle(SETTLE_MS),
                last: BTreeMap::new(),
                alive_uavs: BTreeSet::new(),
                gone_since: BTreeMap::new(),
            })),
            start,
            me: me.to_string(),
            first_path: Arc::new(Notify::new()),
        };
        tracing::info!(
            node = me,
            others = ?others,
            "sharing the fleet by rendezvous hashing (hand-off {handoff_ms} ms)"
        );
        let (tx, rx) = mpsc::unbounded_channel();
        let task = ShareTask {
            share: share.clone(),
            keys: keys.clone(),
            status,
            tx,
        };
        // The last paths the other planners remember (ours is empty: we just started).
        let replies = session
            .get(keys.path_any())
            .allowed_destination(Locality::Remote)
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(Duration::from_secs(2))
            .await
            .map_err(zerr)?;
        let mut fetched = 0;
        while let Ok(r) = replies.recv_async().await {
            if let Ok(s) = r.result() {
                task.on_path(s);
                fetched += 1;
            }
        }
        tracing::info!(fetched, "last paths fetched from the other planners");
        tokio::spawn(task.run(planner_sub, uav_sub, path_sub, status_q, paths_q, shutdown));
        Ok((share, rx))
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn now_ms(&self) -> u64 {
        self.start.elapsed().as_millis() as u64
    }

    pub fn me(&self) -> &str {
        &self.me
    }

    /// Whether this planner answers for (and publishes to) `uav` now.
    pub fn may_serve(&self, uav: &str) -> bool {
        let now = self.now_ms();
        self.lock().own.may_serve(uav, now)
    }

    /// Whether this planner answers the plan query on `key` (`<prefix>/uav/<id>/plan`). A key
    /// that names no valid UAV is hashed as it is, so that exactly one planner answers it
    /// (with the error).
    pub fn answers_query(&self, keys: &Keys, key: &str) -> bool {
        match keys.uav_of(key, "plan") {
            Ok(id) => self.may_serve(id.as_str()),
            Err(_) => self.may_serve(key),
        }
    }

    /// The last path published for `uav` by any planner (`None` as well when its payload,
    /// of which only the head was read on arrival, does not decode).
    pub fn last_path(&self, uav: &UavId) -> Option<Remembered> {
        let (bytes, encoding) = {
            let g = self.lock();
            let st = g.last.get(uav)?;
            (st.bytes.clone(), st.encoding)
        };
        match wire::decode::<PathUpdate>(&bytes.to_bytes(), encoding) {
            Ok(update) if update.uav_id == *uav => Some(Remembered { update, encoding }),
            Ok(update) => {
                tracing::warn!("the last path of {uav} is for {}: ignored", update.uav_id);
                None
            }
            Err(e) => {
                tracing::warn!("the last path of {uav} does not decode: {e}");
                None
            }
        }
    }

    /// Remembers the update `bytes` (revision `revision` for `uav`, in `encoding`) that this
    /// planner has just put. The path subscriber hears the other planners only, so our own
    /// updates never come back through the session: no copy of each payload, no wake-up of
    /// this task per update of a burst, and no re-check sent to the serve loop, which would
    /// wait for the state lock once per streamed update and stall plan queries until the
    /// repair ends.
    pub fn published(&self, uav: &UavId, revision: u64, encoding: WireEncoding, bytes: ZBytes) {
        let first = {
            let mut g = self.lock();
            let known = g.last.get(uav).map(|r| r.revision);
            if known.is_none_or(|r| revision > r) {
                let stored = Stored {
                    revision,
                    encoding,
                    bytes,
                };
                g.last.insert(uav.clone(), stored);
            }
            known.is_none()
        };
        if first {
            self.first_path.notify_one();
        }
    }

    /// The live planners in this planner's view.
    pub fn planners(&self) -> Vec<String> {
        self.lock().own.planners().map(str::to_string).collect()
    }
}

/// The key of `planner`'s status queryable.
pub fn status_key(keys: &Keys, planner: &str) -> String {
    crate::ops_cmd::status_key(keys.prefix(), planner)
}

struct ShareTask {
    share: Share,
    keys: Keys,
    status: StatusFn,
    tx: mpsc::UnboundedSender<Transfer>,
}

type Sub = zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<Sample>>;
type Qbl = zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<Query>>;

impl ShareTask {
    async fn run(
        self,
        planner_sub: Sub,
        uav_sub: Sub,
        path_sub: Sub,
        status_q: Qbl,
        paths_q: Qbl,
        mut shutdown: watch::Receiver<bool>,
    ) {
        let mut tick = tokio::time::interval(RECONCILE_EVERY);
        loop {
            // Whether the membership (planners, live UAVs, UAVs with a path) may have changed.
            let changed = tokio::select! {
                _ = net::wait_shutdown(&mut shutdown) => break,
                s = planner_sub.recv_async() => match s {
                    Ok(s) => { self.on_planner(&s); true }
                    Err(_) => break,
                },
                s = uav_sub.recv_async() => match s {
                    Ok(s) => { self.on_uav(&s); true }
                    Err(_) => break,
                },
                s = path_sub.recv_async() => match s {
                    Ok(s) => self.on_path(&s),
                    Err(_) => break,
                },
                q = status_q.recv_async() => match q {
                    Ok(q) => { self.on_status(q).await; false }
                    Err(_) => break,
                },
                q = paths_q.recv_async() => match q {
                    Ok(q) => { self.on_paths_query(q).await; false }
                    Err(_) => break,
                },
                _ = self.share.first_path.notified() => true,
                _ = tick.tick() => true,
            };
            if changed {
                self.reconcile();
            }
        }
    }

    fn on_planner(&self, s: &Sample) {
        let Ok(id) = self.keys.alive_id_of(s.key_expr().as_str(), Role::Planner) else {
            tracing::warn!("ignored a planner token with a bad key: {}", s.key_expr());
            return;
        };
        let now = self.share.now_ms();
        let mut g = self.share.lock();
        let changed = match s.kind() {
            SampleKind::Put => g.own.planner_joined(&id, now),
            SampleKind::Delete => id != self.share.me && g.own.planner_left(&id, now),
        };
        if changed {
            let planners: Vec<&str> = g.own.planners().collect();
            tracing::info!(planner = %id, kind = %s.kind(), ?planners, "planner membership changed");
        }
    }

    fn on_uav(&self, s: &Sample) {
        let Ok(id) = self.keys.alive_id_of(s.key_expr().as_str(), Role::Uav) else {
            return;
        };
        let now = self.share.now_ms();
        let mut g = self.share.lock();
        match s.kind() {
            SampleKind::Put => {
                g.gone_since.remove(&id);
                g.alive_uavs.insert(id);
            }
            SampleKind::Delete => {
                g.alive_uavs.remove(&id);
                g.gone_since.insert(id, now);
            }
        }
    }

    /// Remembers a path update (only its head is decoded: a burst of updates goes through
    /// here). Returns true when the UAV had no path remembered before.
    fn on_path(&self, s: &Sample) -> bool {
        let encoding = match net::wire_encoding(s.encoding()) {
            Ok(e) => e,
            Err(e) => {
                tracing::warn!("ignored a path update on {}: {e}", s.key_expr());
                return false;
            }
        };
        let head: PathHead =
            match wire::decode_prefix::<PathUpdate, PathHead>(&s.payload().to_bytes(), encoding) {
                Ok(h) => h,
                Err(e) => {
                    tracing::warn!("ignored a path update on {}: {e}", s.key_expr());
                    return false;
                }
            };
        // The key names the UAV; a payload for another UAV is not trusted.
        match self.keys.uav_of(s.key_expr().as_str(), "path") {
            Ok(id) if id == head.uav_id => {}
            _ => {
                tracing::warn!(
                    "ignored a path update for {} on {}",
                    head.uav_id,
                    s.key_expr()
                );
                return false;
            }
        }
        let id = head.uav_id;
        let (new_uav, recheck) = {
            let mut g = self.share.lock();
            let known = g.last.get(&id).map(|r| r.revision);
            let newer = known.is_none_or(|r| head.revision > r);
            if newer {
                let stored = Stored {
                    revision: head.revision,
                    encoding,
                    bytes: ZBytes::from(s.payload().to_bytes().into_owned()),
                };
                g.last.insert(id.clone(), stored);
            }
            (known.is_none(), newer && g.own.is_serving(id.as_str()))
        };
        // A newer path for a UAV we serve (another planner's reply in flight while ownership
        // moved, say): the serve loop continues from it. (Our own updates do not come here.)
        if recheck {
            let _ = self.tx.send(Transfer {
                gained: vec![id.to_string()],
                lost: Vec::new(),
            });
        }
        new_uav
    }

    async fn on_status(&self, q: Query) {
        let (mut body, serving) = {
            let g = self.share.lock();
            let serving: Vec<String> = g.own.serving().map(str::to_string).collect();
            let v = json!({
                "planner": self.share.me,
                "planners": g.own.planners().collect::<Vec<_>>(),
                "serving": serving,
                "alive_uavs": g.alive_uavs.iter().collect::<Vec<_>>(),
                "last_revisions": g.last.iter()
                    .map(|(k, r)| (k.to_string(), json!(r.revision)))
                    .collect::<serde_json::Map<_, _>>(),
            });
            (v, serving)
        };
        if let (Value::Object(extra), Value::Object(obj)) = ((self.status)(&serving), &mut body) {
            obj.extend(extra);
        }
        // Reply on our own (concrete) key, not on the query's possibly wildcard key: the
        // router's ACL lets a planner reply on its own status key only.
        let key = status_key(&self.keys, &self.share.me);
        if let Err(e) = q
            .reply(key, body.to_string())
            .encoding(Encoding::APPLICATION_JSON)
            .await
        {
            tracing::warn!("status reply failed: {e}");
        }
    }

    /// Answers a query on `<prefix>/uav/<id or *>/path` with the last path of every matching
    /// UAV, each on its own key, as it was published (payload and encoding).
    async fn on_paths_query(&self, q: Query) {
        let matching: Vec<(String, ZBytes, WireEncoding)> = {
            let g = self.share.lock();
            g.last
                .iter()
                .filter_map(|(id, r)| {
                    let key = self.keys.path(id);
                    let k = KeyExpr::try_from(key.as_str()).ok()?;
                    q.key_expr()
                        .intersects(&k)
                        .then(|| (key, r.bytes.clone(), r.encoding))
                })
                .collect()
        };
        for (key, bytes, enc) in matching {
            if let Err(e) = q.reply(key, bytes).encoding(net::zenoh_encoding(enc)).await {
                tracing::warn!("path reply failed: {e}");
            }
        }
    }

    fn reconcile(&self) {
        let now = self.share.now_ms();
        let t = {
            let mut g = self.share.lock();
            let Inner {
                own,
                last,
                alive_uavs,
                gone_since,
            } = &mut *g;
            gone_since.retain(|id, since| {
                let keep = now.saturating_sub(*since) < FORGET_AFTER_MS;
                if !keep && let Ok(id) = UavId::new(id.as_str()) {
                    last.remove(&id);
                }
                keep
            });
            // Every UAV with a path to continue; only live ones are taken over.
            own.reconcile(
                last.keys().map(UavId::as_str),
                |u| alive_uavs.contains(u),
                now,
            )
        };
        if !t.is_empty() {
            tracing::info!(gained = ?t.gained, lost = ?t.lost, "UAV ownership changed");
            let _ = self.tx.send(t);
        }
    }
}

// ---------------------------------------------------------------------------------------
// Continuing a UAV that this planner gains.
// ---------------------------------------------------------------------------------------

/// What to do with a UAV this planner has just gained (or whose remembered path changed).
#[derive(Debug)]
pub enum Continuation {
    /// The remembered path, now held by this planner under a higher revision: publish it.
    Publish(Box<PathUpdate>, WireEncoding),
    /// The remembered path is no longer clear on the current map (it changed while the UAV
    /// had no owner): plan again from where the UAV is, to the same goal.
    Replan(PlanRequest, WireEncoding),
    /// Nothing to continue: no remembered path, this planner already holds that revision or
    /// a newer one, or the UAV has arrived.
    Nothing,
}

/// The goal and request options a new owner keeps for a path it did not plan: the end of
/// the path (with the trajectory's final heading) and the Dubins radius the path was smoothed
/// with (0 = none); the rest of the original request is not published, so it gets the
/// defaults.
pub fn goal_and_options(path: &PlannedPath) -> Option<(Goal, RequestOptions)> {
    let end = path.waypoints.last()?;
    let heading_rad = path.trajectory.as_ref().map(|t| t.end_pose().heading_rad);
    let radius = path.trajectory.as_ref().map_or(0.0, |t| {
        t.segments.iter().map(|s| s.radius_m).fold(0.0, f64::max)
    });
    Some((
        Goal {
            x_m: end.x_m,
            y_m: end.y_m,
            heading_rad,
        },
        RequestOptions {
            turn_radius_m: Some(radius),
            ..RequestOptions::default()
        },
    ))
}

/// Takes `rem` (a UAV's last published path) over into `fleet` on `map`.
pub fn continue_uav(fleet: &mut Fleet, map: &VersionedMap, rem: &Remembered) -> Continuation {
    let up = &rem.update;
    let id = &up.uav_id;
    if fleet.held(id).is_some_and(|h| h.revision >= up.revision) {
        return Continuation::Nothing;
    }
    if fleet
        .last_state(id)
        .is_some_and(|s| s.mode == UavMode::Arrived)
    {
        return Continuation::Nothing;
    }
    let Some((goal, options)) = goal_and_options(&up.path) else {
        return Continuation::Nothing;
    };
    let same_map = up.map_epoch == map.epoch && up.map_version == map.version;
    let goal_cell = map.grid.cell_at(goal.point());
    let clear = same_map || planning::path_is_clear(&map.grid, &up.path.waypoints);
    let (true, Some(goal_cell)) = (clear, goal_cell) else {
        let start = fleet.last_state(id).map_or(up.path.start, |s| s.pose);
        fleet.revisions_above(up.revision);
        let req = PlanRequest {
            uav_id: id.clone(),
            request_id: 0,
            start,
            goal,
            options,
        };
        return Continuation::Replan(req, rem.encoding);
    };
    fleet.revisions_above(up.revision);
    match fleet.hold(
        id,
        map,
        goal,
        goal_cell,
        options,
        up.path.clone(),
        rem.encoding,
    ) {
        Ok(u) => Continuation::Publish(Box::new(u), rem.encoding),
        Err(e) => {
            tracing::warn!(uav = %id, "cannot take the UAV over: {e}");
            Continuation::Nothing
        }
    }
}
