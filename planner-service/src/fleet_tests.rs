//! Fleet logic without Zenoh: which paths a delta touches, where repairs start, revisions,
//! holding, liveliness expiry.

use super::*;
use common::delta::{MapDelta, Patch};
use common::search::Budget;
use common::wire::PlanRequest;

struct At(f64);
impl Clock for At {
    fn now_s(&self) -> f64 {
        self.0
    }
}

fn cfg() -> FleetConfig {
    FleetConfig {
        repair: RepairKind::Borderland,
        smooth: SmoothSettings {
            default_turn_radius_m: 0.0,
            min_turn_radius_m: 2.5,
        },
        prediction_latency_s: 0.5,
        max_state_age_s: 5.0,
        uav_grace_s: 3.0,
        repair_timeout_s: 10.0,
        max_expansions: u64::MAX,
        max_uavs: 100,
        repair_threads: 1,
        share_repairs: true,
    }
}

/// 40 x 40 cells of 10 m, risk 0.2.
fn map() -> VersionedMap {
    VersionedMap::new(RiskGrid::uniform(40, 40, 10.0, 0.2).unwrap(), 1, 1)
}

fn id(s: &str) -> UavId {
    UavId::new(s).unwrap()
}

fn request(uav: &str, sx: f64, sy: f64, gx: f64, gy: f64) -> PlanRequest {
    PlanRequest {
        uav_id: id(uav),
        request_id: 1,
        start: pose(sx, sy, 0.0),
        goal: Goal {
            x_m: gx,
            y_m: gy,
            heading_rad: None,
        },
        options: RequestOptions {
            turn_radius_m: Some(0.0),
            ..RequestOptions::default()
        },
    }
}

fn plan_and_hold(fleet: &mut Fleet, m: &VersionedMap, r: &PlanRequest) -> PathUpdate {
    let (path, goal_cell) =
        planning::plan_request(m, r, &cfg().smooth, &Budget::unlimited(), &|| 0.0).unwrap();
    fleet
        .hold(
            &r.uav_id,
            m,
            r.goal,
            goal_cell,
            r.options,
            path,
            WireEncoding::Json,
        )
        .unwrap()
}

/// A no-fly block over columns x0..x0+w, rows y0..y0+h, as a delta from `m`.
fn block(m: &VersionedMap, x0: u32, y0: u32, w: u32, h: u32) -> MapDelta {
    MapDelta {
        epoch: m.epoch,
        base_version: m.version,
        version: m.version + 1,
        patches: vec![Patch {
            x0,
            y0,
            width: w,
            height: h,
            values: vec![1.0; (w * h) as usize],
        }],
    }
}

fn state(uav: &str, x: f64, y: f64, heading: f64, speed: f64, rev: u64, seq: u64) -> UavState {
    UavState {
        uav_id: id(uav),
        pose: pose(x, y, heading),
        speed_mps: speed,
        path_revision: rev,
        progress_m: 0.0,
        mode: UavMode::Following,
        seq,
    }
}

#[test]
fn a_delta_repairs_only_the_path_it_touches() {
    let mut m = map();
    let mut fleet = Fleet::new(cfg(), 0);
    // A flies west -> east along y = 205 m (row 19); B along y = 35 m (row 36).
    let a = plan_and_hold(&mut fleet, &m, &request("a", 15.0, 205.0, 385.0, 205.0));
    let b = plan_and_hold(&mut fleet, &m, &request("b", 15.0, 35.0, 385.0, 35.0));
    assert_eq!((a.revision, b.revision), (1, 2));
    assert_eq!(a.reason, PathReason::Planned);
    // A no-fly block on A's line, far from B's.
    let d = block(&m, 18, 15, 4, 10);
    let diff = m.apply(&d).unwrap();
    let ups = fleet.on_map_change(&m, &diff, &At(0.0));
    assert_eq!(ups.len(), 1, "{ups:?}");
    let up = &ups[0];
    assert_eq!(up.uav_id, id("a"));
    assert_eq!(up.revision, 3);
    assert_eq!(up.reason, PathReason::RepairedBorderland);
    assert_eq!(up.map_version, 2);
    assert!(planning::path_is_clear(&m.grid, &up.path.waypoints));
    assert_eq!(
        up.path.waypoints.last().copied(),
        Some(Point::new(385.0, 205.0))
    );
    assert_eq!(fleet.held(&id("a")).unwrap().revision, 3);
    assert_eq!(fleet.held(&id("b")).unwrap().revision, 2);
    // The same change again touches nothing new: B untouched, A's new path avoids it.
    let ups = fleet.on_map_change(&m, &diff, &At(0.0));
    assert!(ups.is_empty(), "{ups:?}");
}

#[test]
fn repairs_start_at_the_predicted_pose() {
    let mut m = map();
    let mut fleet = Fleet::new(cfg(), 100);
    let a = plan_and_hold(&mut fleet, &m, &request("a", 15.0, 205.0, 385.0, 205.0));
    assert_eq!(a.revision, 101);
    // Reported at x = 55 m, 10 m/s, 1.5 s old: 10 * (0.5 + 1.5) = 20 m further, x = 75 m.
    assert!(fleet.on_state(state("a", 55.0, 205.0, 0.0, 10.0, a.revision, 1), 8.5));
    let d = block(&m, 18, 15, 4, 10);
    let diff = m.apply(&d).unwrap();
    let ups = fleet.on_map_change(&m, &diff, &At(10.0));
    assert_eq!(ups.len(), 1);
    let p = &ups[0].path;
    let first = p.waypoints[0];
    assert!(
        (first.x_m - 75.0).abs() < 1e-6 && (first.y_m - 205.0).abs() < 1e-6,
        "{first:?}"
    );
    assert!((p.start.x_m - 75.0).abs() < 1e-6 && p.start.heading_rad.abs() < 1e-9);
    // A state for a revision that is already older does not matter: still from x = 75.
    // A reordered state (lower seq) is dropped.
    assert!(!fleet.on_state(state("a", 0.0, 0.0, 0.0, 0.0, 0, 0), 10.0));
    // Non-finite numbers (bincode carries them) are dropped, whatever their seq.
    for (x, speed) in [(f64::NAN, 1.0), (55.0, f64::INFINITY)] {
        assert!(!fleet.on_state(state("a", x, 205.0, 0.0, speed, a.revision, 9), 10.0));
    }
    let kept = fleet.last_state(&id("a")).unwrap();
    assert_eq!((kept.pose.x_m, kept.seq), (55.0, 1));
}

#[test]
fn a_path_already_flown_past_the_change_is_not_repaired() {
    let mut m = map();
    let mut fleet = Fleet::new(cfg(), 0);
    let a = plan_and_hold(&mut fleet, &m, &request("a", 15.0, 205.0, 385.0, 205.0));
    // Block at columns 3..5 (x 30..60 m); the UAV is at x = 200 m already.
    fleet.on_state(state("a", 200.0, 205.0, 0.0, 5.0, a.revision, 1), 0.0);
    let diff = m.apply(&block(&m, 3, 15, 3, 10)).unwrap();
    assert!(fleet.on_map_change(&m, &diff, &At(0.0)).is_empty());
}

#[test]
fn no_path_means_hold_then_retry_when_it_opens() {
    let mut m = map();
    let mut fleet = Fleet::new(cfg(), 0);
    plan_and_hold(&mut fleet, &m, &request("a", 15.0, 205.0, 385.0, 205.0));
    // A full-height wall at columns 20..21 cuts the map in two.
    let diff = m.apply(&block(&m, 20, 0, 2, 40)).unwrap();
    let ups = fleet.on_map_change(&m, &diff, &At(0.0));
    assert_eq!(ups.len(), 1);
    assert_eq!(ups[0].reason, PathReason::NoPath);
    assert_eq!(ups[0].path.waypoints, vec![Point::new(15.0, 205.0)]);
    assert!(fleet.held(&id("a")).unwrap().holding);
    // Another change that does not open the wall: no new revision.
    let diff = m.apply(&block(&m, 30, 30, 1, 1)).unwrap();
    assert!(fleet.on_map_change(&m, &diff, &At(0.0)).is_empty());
    // Lifting one cell of the wall (a decrease, M_diff is empty) opens a way.
    let lift = MapDelta {
        epoch: 1,
        base_version: m.version,
        version: m.version + 1,
        patches: vec![Patch {
            x0: 20,
            y0: 5,
            width: 2,
            height: 1,
            values: vec![0.2, 0.2],
        }],
    };
    let diff = m.apply(&lift).unwrap();
    assert!(diff.is_empty());
    let ups = fleet.on_map_change(&m, &diff, &At(0.0));
    assert_eq!(ups.len(), 1);
    assert!(planning::path_is_clear(&m.grid, &ups[0].path.waypoints));
    assert!(!fleet.held(&id("a")).unwrap().holding);
}

#[test]
fn liveliness_expiry_after_grace() {
    let m = map();
    let mut fleet = Fleet::new(cfg(), 0);
    plan_and_hold(&mut fleet, &m, &request("a", 15.0, 205.0, 385.0, 205.0));
    plan_and_hold(&mut fleet, &m, &request("b", 15.0, 35.0, 385.0, 35.0));
    fleet.on_alive(&id("a"));
    fleet.on_alive(&id("b"));
    fleet.on_gone(&id("a"), 10.0);
    assert!(fleet.expire(12.9).is_empty());
    // back within the grace period: kept
    fleet.on_gone(&id("b"), 10.0);
    fleet.on_alive(&id("b"));
    assert_eq!(fleet.expire(13.0), vec![id("a")]);
    assert!(!fleet.contains(&id("a")));
    assert!(fleet.contains(&id("b")));
    assert_eq!(fleet.encoding_of(&id("b")), WireEncoding::Json);
}

#[test]
fn fleet_size_is_bounded() {
    let m = map();
    let mut fleet = Fleet::new(
        FleetConfig {
            max_uavs: 1,
            ..cfg()
        },
        0,
    );
    plan_and_hold(&mut fleet, &m, &request("a", 15.0, 205.0, 385.0, 205.0));
    let r = request("b", 15.0, 35.0, 385.0, 35.0);
    let (path, gc) =
        planning::plan_request(&m, &r, &cfg().smooth, &Budget::unlimited(), &|| 0.0).unwrap();
    assert_eq!(
        fleet.hold(
            &r.uav_id,
            &m,
            r.goal,
            gc,
            r.options,
            path,
            WireEncoding::Bincode
        ),
        Err(FleetFull(1))
    );
    assert!(!fleet.on_state(state("c", 1.0, 1.0, 0.0, 0.0, 0, 1), 0.0));
}

#[test]
fn every_repair_method_is_wired_in() {
    for (kind, reason) in [
        (RepairKind::Borderland, PathReason::RepairedBorderland),
        (RepairKind::Dstarlite, PathReason::RepairedDstarLite),
        (RepairKind::Riskastar, PathReason::RepairedFull),
    ] {
        let mut m = map();
        let mut fleet = Fleet::new(
            FleetConfig {
                repair: kind,
                ..cfg()
            },
            0,
        );
        plan_and_hold(&mut fleet, &m, &request("a", 15.0, 205.0, 385.0, 205.0));
        let diff = m.apply(&block(&m, 18, 15, 4, 10)).unwrap();
        let ups = fleet.on_map_change(&m, &diff, &At(0.0));
        assert_eq!(ups.len(), 1, "{kind:?}");
        assert_eq!(ups[0].reason, reason, "{kind:?}");
        assert!(
            planning::path_is_clear(&m.grid, &ups[0].path.waypoints),
            "{kind:?}"
        );
        assert_eq!(
            ups[0].path.waypoints.last().copied(),
            Some(Point::new(385.0, 205.0)),
            "{kind:?}"
        );
    }
}

/// `n` UAVs flying west -> east on rows spread over the map, smoothed (radius 15 m), some
/// with a reported state part-way along.
fn busy_fleet(kind: RepairKind, threads: usize, m: &VersionedMap, n: usize) -> Fleet {
    let smooth = SmoothSettings {
        default_turn_radius_m: 15.0,
        min_turn_radius_m: 2.5,
    };
    let mut fleet = Fleet::new(
        FleetConfig {
            repair: kind,
            smooth,
            repair_threads: threads,
            ..cfg()
        },
        1000,
    );
    for i in 0..n {
        let y = 15.0 + 10.0 * (i % 37) as f64;
        let sx = 15.0 + (i / 37) as f64 * 20.0;
        // Every fifth stays west of every change.
        let (gx, gy) = if i % 5 == 0 {
            (155.0, y)
        } else {
            (385.0 - (i % 3) as f64 * 30.0, 395.0 - y)
        };
        let mut r = request(&format!("u{i:03}"), sx, y, gx, gy);
        r.options.turn_radius_m = None;
        let (path, goal_cell) =
            planning::plan_request(m, &r, &smooth, &Budget::unlimited(), &|| 0.0).unwrap();
        fleet
            .hold(
                &r.uav_id,
                m,
                r.goal,
                goal_cell,
                r.options,
                path,
                WireEncoding::Bincode,
            )
            .unwrap();
        if i % 4 == 1 {
            let rev = fleet.held(&r.uav_id).unwrap().revision;
            fleet.on_state(
                state(&format!("u{i:03}"), sx + 20.0, y, 0.0, 5.0, rev, 1),
                0.0,
            );
        }
    }
    fleet
}

/// The updates of three map changes (a block across many paths, a wall that leaves some
/// UAVs without a path, the wall lifted) and the fleet's held revisions after each.
fn three_changes(mut fleet: Fleet, m0: &VersionedMap) -> Vec<(Vec<PathUpdate>, Vec<u64>)> {
    let mut m = m0.clone();
    let mut out = Vec::new();
    let lift = |m: &VersionedMap| MapDelta {
        epoch: m.epoch,
        base_version: m.version,
        version: m.version + 1,
        patches: vec![Patch {
            x0: 30,
            y0: 0,
            width: 1,
            height: 40,
            values: vec![0.2; 40],
        }],
    };
    for step in 0..3 {
        let d = match step {
            0 => block(&m, 18, 4, 4, 26),
            1 => block(&m, 30, 0, 1, 40),
            _ => lift(&m),
        };
        let diff = m.apply(&d).unwrap();
        let mut streamed = Vec::new();
        fleet.on_map_change_with(&m, &diff, &At(1.0), &mut |u, enc| {
            assert_eq!(enc, WireEncoding::Bincode);
            streamed.push(u);
        });
        let revs: Vec<u64> = (0..60)
            .map(|i| fleet.held(&id(&format!("u{i:03}"))).unwrap().revision)
            .collect();
        out.push((streamed, revs));
    }
    out
}

/// Sharing work between the repairs of a change (`FleetConfig::share_repairs`) changes no
/// update, for every repair method: the same paths, revisions and reasons, on one thread or
/// three, while the memo did answer searches and Dubins solutions.
#[test]
fn shared_repairs_equal_unshared_ones() {
    let m = map();
    let fleet = |kind: RepairKind, share: bool, threads: usize| {
        let mut f = busy_fleet(kind, threads, &m, 60);
        f.cfg.share_repairs = share;
        f
    };
    // Every method smooths through the memo; Borderland also searches through it.
    for kind in [
        RepairKind::Borderland,
        RepairKind::Dstarlite,
        RepairKind::Riskastar,
    ] {
        let alone = three_changes(fleet(kind, false, 1), &m);
        for threads in [1, 3] {
            let shared = three_changes(fleet(kind, true, threads), &m);
            assert_eq!(alone.len(), shared.len());
            for (step, (a, s)) in alone.iter().zip(&shared).enumerate() {
                assert!(!a.0.is_empty(), "{kind:?} step {step}: nothing repaired");
                assert_eq!(
                    a.0, s.0,
                    "{kind:?}, {threads} threads, step {step}: updates"
                );
                assert_eq!(
                    a.1, s.1,
                    "{kind:?}, {threads} threads, step {step}: revisions"
                );
            }
        }
    }
    // The memo was used by the fleet's own repairs of the first change (three threads).
    let mut f = fleet(RepairKind::Borderland, true, 3);
    let mut m1 = m.clone();
    let diff = m1.apply(&block(&m1, 18, 4, 4, 26)).unwrap();
    let mut repaired = 0;
    f.on_map_change_with(&m1, &diff, &At(1.0), &mut |_, _| repaired += 1);
    let st = f.last_shared().expect("sharing is on");
    assert!(repaired > 10, "{repaired} repaired");
    assert!(st.search_hits > 0 && st.search_runs > 0, "{st:?}");
    // These UAVs fly rows of their own, so they share little (no leg checks at all); the
    // memo's tests in `common` cover UAVs on one street.
    assert!(st.dubins_hits > 0 && st.dubins_runs > 0, "{st:?}");
    let mut off = fleet(RepairKind::Borderland, false, 3);
    off.on_map_change_with(&m1, &diff, &At(1.0), &mut |_, _| {});
    assert_eq!(off.last_shared(), None);
}

/// Every curve the fleet holds carries the record of the check it passed before it was
/// published, on the map it was published on: planned ones on the first map, repaired ones
/// on the changed map, so that the next repair's check can pass the legs it keeps on it.
#[test]
fn held_curves_carry_the_record_of_their_flight_check() {
    let m = map();
    let mut f = busy_fleet(RepairKind::Borderland, 2, &m, 40);
    let ids: Vec<UavId> = (0..40).map(|i| id(&format!("u{i:03}"))).collect();
    let planned: Vec<_> = ids
        .iter()
        .filter_map(|u| f.held(u)?.path.trajectory.as_ref())
        .collect();
    assert!(planned.len() >= 35, "{} curves", planned.len());
    assert!(planned.iter().all(|t| t.flight_check.is_for(&m.grid)));
    let mut m1 = m.clone();
    let diff = m1.apply(&block(&m1, 18, 4, 4, 26)).unwrap();
    let ups = f.on_map_change(&m1, &diff, &At(1.0));
    let repaired: Vec<&UavId> = ups
        .iter()
        .filter(|u| u.path.trajectory.is_some())
        .map(|u| &u.uav_id)
        .collect();
    assert!(repaired.len() > 10, "{} repaired", repaired.len());
    for u in ids.iter() {
        let Some(t) = f.held(u).and_then(|h| h.path.trajectory.as_ref()) else {
            continue;
        };
        if repaired.contains(&u) {
            assert!(t.flight_check.is_for(&m1.grid), "{u}");
        } else {
            // Not repaired: still the record of the first map, which the next change's
            // check will not use (its grid is gone).
            assert!(t.flight_check.is_for(&m.grid), "{u}");
        }
    }
}

#[test]
fn parallel_repairs_equal_serial_ones() {
    let m = map();
    for kind in [
        RepairKind::Borderland,
        RepairKind::Dstarlite,
        RepairKind::Riskastar,
    ] {
        let serial = three_changes(busy_fleet(kind, 1, &m, 60), &m);
        let parallel = three_changes(busy_fleet(kind, 3, &m, 60), &m);
        assert_eq!(serial.len(), parallel.len());
        for (step, (s, p)) in serial.iter().zip(&parallel).enumerate() {
            assert!(!s.0.is_empty(), "{kind:?} step {step}: nothing repaired");
            assert_eq!(s.0, p.0, "{kind:?} step {step}: updates differ");
            assert_eq!(s.1, p.1, "{kind:?} step {step}: held revisions differ");
            // In UAV id order, revisions consecutive from the first.
            for w in s.0.windows(2) {
                assert!(w[0].uav_id < w[1].uav_id, "{kind:?} step {step}");
                assert_eq!(w[0].revision + 1, w[1].revision, "{kind:?} step {step}");
            }
        }
        // The wall leaves the UAVs beyond it without a path, the lift lets them go on.
        assert!(
            serial[1].0.iter().any(|u| u.reason == PathReason::NoPath),
            "{kind:?}"
        );
        assert!(
            serial[2]
                .0
                .iter()
                .any(|u| u.reason == PathReason::RepairedFull),
            "{kind:?}"
        );
        for (s, _) in &serial {
            for u in s.iter().filter(|u| u.reason != PathReason::NoPath) {
                assert!(u.path.trajectory.is_some(), "{kind:?}: {}", u.uav_id);
            }
        }
    }
}

#[test]
fn holding_paths_allocates_no_repair_workspace() {
    let m = map();
    let mut fleet = busy_fleet(RepairKind::Borderland, 2, &m, 60);
    assert_eq!(fleet.workspace_memory(), (0, 0));
    let mut m1 = m.clone();
    let diff = m1.apply(&block(&m, 18, 4, 4, 26)).unwrap();
    assert!(!fleet.on_map_change(&m1, &diff, &At(1.0)).is_empty());
    let (n, bytes) = fleet.workspace_memory();
    assert_eq!(n, 2, "one workspace per repair thread");
    assert!(bytes > 0 && bytes < 2 * 1024 * 1024, "{bytes}");
}

/// The right-angle corner at (205, 205) m of [`hold_corner`], rounded with `radius_m`: the
/// curve cuts inside the corner, away from the polyline.
fn corner(m: &VersionedMap, radius_m: f64) -> (Vec<Point>, common::smooth::Trajectory) {
    let pts = vec![
        Point::new(55.0, 205.0),
        Point::new(205.0, 205.0),
        Point::new(205.0, 355.0),
    ];
    let traj = planning::smooth(&m.grid, &pts, radius_m, 2.5, 0.0, None).unwrap();
    (pts, traj)
}

/// A cell the curve passes over but the polyline `pts` does not.
fn under_curve_off_polyline(
    m: &VersionedMap,
    pts: &[Point],
    traj: &common::smooth::Trajectory,
) -> Cell {
    let on_polyline = common::los::polyline_cells(&m.grid, pts);
    traj.sample(1.0)
        .into_iter()
        .filter_map(|p| m.grid.cell_at(p.point()))
        .find(|c| !on_polyline.contains(c))
        .expect("the curve leaves the polyline's cells")
}

/// The UAV ids and revisions of `ups`, in order.
fn revisions(ups: &[PathUpdate]) -> Vec<(&str, u64)> {
    ups.iter()
        .map(|u| (u.uav_id.as_str(), u.revision))
        .collect()
}

/// [`revisions`] with each update's reason.
fn revisions_and_reasons(ups: &[PathUpdate]) -> Vec<(&str, u64, PathReason)> {
    ups.iter()
        .map(|u| (u.uav_id.as_str(), u.revision, u.reason))
        .collect()
}

/// Holds UAV "a" on [`corner`] with `radius_m`. Returns the polyline and the curve.
fn hold_corner(
    m: &VersionedMap,
    fleet: &mut Fleet,
    radius_m: f64,
) -> (Vec<Point>, common::smooth::Trajectory) {
    let (pts, traj) = corner(m, radius_m);
    let poly = Polyline::new(&m.grid, pts.clone()).unwrap();
    let cells = common::los::polyline_cells(&m.grid, &pts);
    let start = pose(55.0, 205.0, 0.0);
    let path = planning::planned_path(&m.grid, cells, poly, Some(traj.clone()), start, 0, 0.0);
    let goal = Goal {
        x_m: 205.0,
        y_m: 355.0,
        heading_rad: None,
    };
    let goal_cell = m.grid.cell_at(goal.point()).unwrap();
    let options = RequestOptions {
        turn_radius_m: Some(radius_m),
        ..RequestOptions::default()
    };
    fleet
        .hold(
            &id("a"),
            m,
            goal,
            goal_cell,
            options,
            path,
            WireEncoding::Bincode,
        )
        .unwrap();
    (pts, traj)
}

#[test]
fn a_change_under_the_curve_but_off_the_polyline_is_smoothed_again() {
    let mut m = map();
    let mut fleet = Fleet::new(cfg(), 0);
    let (pts, traj) = hold_corner(&m, &mut fleet, 30.0);
    let under_curve = under_curve_off_polyline(&m, &pts, &traj);
    let diff = m
        .apply(&block(&m, under_curve.x, under_curve.y, 1, 1))
        .unwrap();
    let ups = fleet.on_map_change(&m, &diff, &At(0.0));
    assert_eq!(ups.len(), 1, "{ups:?}");
    let p = &ups[0].path;
    assert_eq!(ups[0].reason, PathReason::RepairedBorderland);
    assert_eq!(p.waypoints, pts, "the polyline stays");
    assert!(planning::path_is_clear(&m.grid, &p.waypoints));
    let t = p
        .trajectory
        .as_ref()
        .expect("the same polyline is smoothed again");
    assert!(
        t.is_clear(&m.grid),
        "the new curve avoids the new no-fly cell"
    );
}

/// A new no-fly cell that the held curve does not touch but passes closer than half the
/// flight clearance, off the polyline: the repair keeps the polyline, and the curve is
/// smoothed again with its clearance (it was kept as it was, which the touch test had just
/// called too close).
#[test]
fn a_change_too_close_to_the_curve_is_smoothed_again() {
    let mut m = map();
    let mut fleet = Fleet::new(cfg(), 0);
    let c = common::smooth::flight_clearance_m(&m.grid);
    // A radius whose curve passes some cell off the polyline closer than c / 2 without
    // touching it, and that cell.
    let near_cell = |radius: f64| {
        let (pts, traj) = corner(&m, radius);
        let on_polyline = common::los::polyline_cells(&m.grid, &pts);
        let samples: Vec<Point> = traj.sample(0.01).iter().map(|q| q.point()).collect();
        (0..m.grid.width())
            .flat_map(|x| (0..m.grid.height()).map(move |y| Cell::new(x, y)))
            .filter(|cell| !on_polyline.contains(cell))
            .find(|&cell| {
                let d = samples
                    .iter()
                    .map(|&q| m.grid.dist_to_cell(cell, q))
                    .fold(f64::INFINITY, f64::min);
                d > 0.05 && d < 0.5 * c - 0.05
            })
    };
    let (radius, near) = (0..100)
        .map(|i| 25.0 + 0.1 * i as f64)
        .find_map(|r| near_cell(r).map(|cell| (r, cell)))
        .expect("some radius passes a cell closer than half the clearance");
    let (pts, _) = hold_corner(&m, &mut fleet, radius);
    let diff = m.apply(&block(&m, near.x, near.y, 1, 1)).unwrap();
    let ups = fleet.on_map_change(&m, &diff, &At(0.0));
    assert_eq!(ups.len(), 1, "{ups:?}");
    let p = &ups[0].path;
    assert_eq!(p.waypoints, pts, "the polyline stays");
    let t = p
        .trajectory
        .as_ref()
        .expect("the same polyline is smoothed again");
    assert!(t.keeps_room(&m.grid, c), "the new curve keeps its room");
}

/// [`Fleet::on_map_change`] with `diff` (or [`Fleet::on_new_map`] without), clock at 0 s,
/// where the work of each UAV in `panics` panics, after it has run, at the attempts listed
/// for it: a repair that dies half-way, with the thread's workspace and the UAV's D* Lite
/// search already written.
fn change_with_panics(
    fleet: &mut Fleet,
    m: &VersionedMap,
    diff: Option<&DiffMap>,
    panics: &[(&str, &[Attempt])],
) -> Vec<PathUpdate> {
    let cfg = fleet.cfg;
    let mut out = Vec::new();
    fleet.run_change(
        m,
        diff.is_some(),
        diff.is_none(),
        &mut |u, _| out.push(u),
        &|ws, job, dstar, attempt| {
            let r = match diff {
                Some(d) => map_change_one(&cfg, ws, dstar, m, d, job, &At(0.0), attempt),
                None => new_map_one(&cfg, ws, dstar, m, job, &At(0.0), attempt),
            };
            if panics
                .iter()
                .any(|(who, at)| job.id.as_str() == *who && at.contains(&attempt))
            {
                panic!("injected panic in the {attempt:?} attempt of {}", job.id);
            }
            r
        },
    );
    out
}

/// UAVs "a" (on row 20, reported at x = 55 m at 10 m/s, so predicted at x = 60 m) and "b"
/// (row 16), both crossed by [`panic_block`], and "c" (row 3), which it leaves alone.
fn abc_fleet(kind: RepairKind, threads: usize, m: &VersionedMap) -> Fleet {
    abc_fleet_k(kind, threads, m, RequestOptions::default().k)
}

/// [`abc_fleet`] with every UAV's plan and full replans at riskA*'s `k`.
fn abc_fleet_k(kind: RepairKind, threads: usize, m: &VersionedMap, k: f64) -> Fleet {
    let req = |uav: &str, sy: f64| {
        let mut r = request(uav, 15.0, sy, 385.0, sy);
        r.options.k = k;
        r
    };
    let mut fleet = Fleet::new(
        FleetConfig {
            repair: kind,
            repair_threads: threads,
            ..cfg()
        },
        0,
    );
    let a = plan_and_hold(&mut fleet, m, &req("a", 205.0));
    plan_and_hold(&mut fleet, m, &req("b", 165.0));
    plan_and_hold(&mut fleet, m, &req("c", 35.0));
    assert!(fleet.on_state(state("a", 55.0, 205.0, 0.0, 10.0, a.revision, 1), 0.0));
    fleet
}

/// No-fly cells over columns 18..22, rows 15..25 (x 180..220 m, y 150..250 m).
fn panic_block(m: &VersionedMap) -> MapDelta {
    block(m, 18, 15, 4, 10)
}

fn method_reason(kind: RepairKind) -> PathReason {
    match kind {
        RepairKind::Borderland => PathReason::RepairedBorderland,
        RepairKind::Dstarlite => PathReason::RepairedDstarLite,
        RepairKind::Riskastar => PathReason::RepairedFull,
    }
}

#[test]
fn a_panicking_repair_falls_back_to_a_full_replan() {
    for kind in [RepairKind::Borderland, RepairKind::Dstarlite] {
        for threads in [1, 2] {
            let what = format!("{kind:?}, {threads} thread(s)");
            let mut m = map();
            let mut fleet = abc_fleet(kind, threads, &m);
            let mut calm = abc_fleet(kind, threads, &m);
            let old_a = fleet.held(&id("a")).unwrap().path.waypoints.clone();
            let diff = m.apply(&panic_block(&m)).unwrap();
            assert!(
                !planning::path_is_clear(&m.grid, &old_a),
                "{what}: A's old path crosses the new no-fly cells"
            );
            let ups = change_with_panics(&mut fleet, &m, Some(&diff), &[("a", &[Attempt::First])]);
            let calm_ups = calm.on_map_change(&m, &diff, &At(0.0));
            assert_eq!(revisions(&ups), [("a", 4), ("b", 5)], "{what}");
            // A: a full riskA* replan from its predicted position, clear of the new cells.
            let a = &ups[0];
            assert_eq!(a.reason, PathReason::RepairedFull, "{what}");
            assert_eq!(a.path.waypoints[0], Point::new(60.0, 205.0), "{what}");
            assert_eq!(
                a.path.waypoints.last().copied(),
                Some(Point::new(385.0, 205.0)),
                "{what}"
            );
            assert!(
                planning::path_is_clear(&m.grid, &a.path.waypoints),
                "{what}"
            );
            assert!(
                common::los::polyline_cells(&m.grid, &a.path.waypoints)
                    .iter()
                    .all(|c| !diff.contains(*c)),
                "{what}"
            );
            let held_a = fleet.held(&id("a")).unwrap();
            assert_eq!((held_a.revision, held_a.holding), (4, false), "{what}");
            assert_eq!(held_a.path, a.path, "{what}");
            // B: repaired by the configured method exactly as without the panic.
            assert_eq!(ups[1].reason, method_reason(kind), "{what}");
            assert_eq!(ups[1], calm_ups[1], "{what}");
            assert_eq!(fleet.held(&id("c")).unwrap().revision, 3, "{what}");
            // The panicked D* Lite search is dropped, B keeps its own.
            assert!(fleet.uavs[&id("a")].dstar.is_none(), "{what}");
            assert_eq!(
                fleet.uavs[&id("b")].dstar.is_some(),
                kind == RepairKind::Dstarlite,
                "{what}"
            );
        }
    }
}

#[test]
fn a_panicking_fallback_holds_the_uav_and_the_fleet_goes_on() {
    for kind in [RepairKind::Borderland, RepairKind::Dstarlite] {
        for threads in [1, 2] {
            let what = format!("{kind:?}, {threads} thread(s)");
            let mut m = map();
            let mut fleet = abc_fleet(kind, threads, &m);
            let mut calm = abc_fleet(kind, threads, &m);
            let diff = m.apply(&panic_block(&m)).unwrap();
            let ups = change_with_panics(
                &mut fleet,
                &m,
                Some(&diff),
                &[("a", &[Attempt::First, Attempt::Full])],
            );
            let calm_ups = calm.on_map_change(&m, &diff, &At(0.0));
            assert_eq!(revisions(&ups), [("a", 4), ("b", 5)], "{what}");
            // A: told to hold at its predicted position, as when no path exists.
            assert_eq!(ups[0].reason, PathReason::NoPath, "{what}");
            assert_eq!(ups[0].path.waypoints, [Point::new(60.0, 205.0)], "{what}");
            let held_a = fleet.held(&id("a")).unwrap();
            assert!(held_a.holding, "{what}");
            assert_eq!(held_a.revision, 4, "{what}");
            // B and C as without the panic.
            assert_eq!(ups[1], calm_ups[1], "{what}");
            for u in ["b", "c"] {
                let (h, hc) = (fleet.held(&id(u)).unwrap(), calm.held(&id(u)).unwrap());
                assert_eq!(
                    (h.revision, &h.path, h.holding),
                    (hc.revision, &hc.path, hc.holding),
                    "{what} {u}"
                );
            }
            assert_eq!(
                fleet.uavs[&id("b")].dstar.is_some(),
                kind == RepairKind::Dstarlite,
                "{what}"
            );
            // The next change (touching no path) is repaired normally: A retries from where
            // it is and flies again, B and C keep their paths.
            let diff = m.apply(&block(&m, 2, 38, 1, 1)).unwrap();
            let ups = fleet.on_map_change(&m, &diff, &At(0.0));
            assert_eq!(ups.len(), 1, "{what}: {ups:?}");
            assert_eq!(
                (ups[0].uav_id.as_str(), ups[0].revision),
                ("a", 6),
                "{what}"
            );
            assert_eq!(ups[0].reason, PathReason::RepairedFull, "{what}");
            assert!(
                planning::path_is_clear(&m.grid, &ups[0].path.waypoints),
                "{what}"
            );
            assert!(!fleet.held(&id("a")).unwrap().holding, "{what}");
            assert_eq!(fleet.held(&id("b")).unwrap().revision, 5, "{what}");
        }
    }
}

/// On a new map (another cell size), a full replan that panics is run once more on a fresh
/// workspace; when that panics too, the UAV holds, with its goal's cell on the new map.
#[test]
fn a_panicking_replan_on_a_new_map_is_retried_then_holds() {
    let m = map();
    let mut fleet = abc_fleet(RepairKind::Dstarlite, 1, &m);
    // The same 400 m x 400 m in 5 m cells, with the no-fly cells of `panic_block`.
    let mut grid = RiskGrid::uniform(80, 80, 5.0, 0.2).unwrap();
    for x in 36..44 {
        for y in 30..50 {
            grid.set(Cell::new(x, y), 1.0).unwrap();
        }
    }
    let m2 = VersionedMap::new(grid, 2, 1);
    let ups = change_with_panics(
        &mut fleet,
        &m2,
        None,
        &[
            ("a", &[Attempt::First]),
            ("b", &[Attempt::First, Attempt::Full]),
        ],
    );
    assert_eq!(
        revisions_and_reasons(&ups),
        [
            ("a", 4, PathReason::Resynced),
            ("b", 5, PathReason::NoPath),
            ("c", 6, PathReason::Resynced),
        ]
    );
    assert_eq!(ups[0].path.waypoints[0], Point::new(60.0, 205.0));
    assert!(planning::path_is_clear(&m2.grid, &ups[0].path.waypoints));
    assert_eq!(ups[1].path.waypoints, [Point::new(15.0, 165.0)]);
    let (a, b) = (fleet.held(&id("a")).unwrap(), fleet.held(&id("b")).unwrap());
    for (h, goal, holding) in [(a, (385.0, 205.0), false), (b, (385.0, 165.0), true)] {
        let on_m2 = m2.grid.cell_at(Point::new(goal.0, goal.1)).unwrap();
        assert_ne!(Some(on_m2), m.grid.cell_at(Point::new(goal.0, goal.1)));
        assert_eq!((h.goal_cell, h.holding), (on_m2, holding));
    }
}

/// The expansions of the fleet's full riskA* replan from `from` to `to` on `m` (what
/// [`Engine::Full`] runs, with a request's default options).
fn full_replan_expansions(m: &VersionedMap, from: Point, to: Point) -> u64 {
    full_replan_expansions_k(m, from, to, RequestOptions::default().k)
}

/// Expansions of a full riskA* replan at `k` from `from` to `to` on `m`.
fn full_replan_expansions_k(m: &VersionedMap, from: Point, to: Point, k: f64) -> u64 {
    let o = RequestOptions::default();
    let opts = PlanOptions {
        algorithm: o.algorithm,
        k,
        ..PlanOptions::default()
    };
    let (start, goal) = (m.grid.cell_at(from).unwrap(), m.grid.cell_at(to).unwrap());
    Searcher::new()
        .search(
            &m.grid,
            start,
            goal,
            &opts,
            &Everywhere,
            &Budget::unlimited(),
        )
        .unwrap()
        .expanded
}

/// After a change, no UAV of `fleet` is left on a path whose part ahead (from where it
/// starts, as [`abc_fleet`]'s states put it at clock 0) enters a no-fly cell of `m`, unless
/// it holds.
fn assert_no_uav_keeps_a_blocked_path(fleet: &Fleet, m: &VersionedMap, what: &str) {
    for (uid, u) in &fleet.uavs {
        let h = u.held.as_ref().unwrap();
        let pred = predicted(&fleet.cfg, u.state.as_ref(), h, 0.0);
        let ahead = planning::remaining_points(&h.path, &pred);
        assert!(
            h.holding || planning::path_is_clear(&m.grid, &ahead),
            "{what}: {uid} keeps a path through a no-fly cell: {:?}",
            h.path.waypoints
        );
    }
}

/// A wall of no-fly cells over columns 18..22, rows 5..35 (x 180..220 m, y 50..350 m),
/// across the paths of [`abc_fleet`]'s A and B.
fn wall(m: &VersionedMap) -> MapDelta {
    block(m, 18, 5, 4, 30)
}

/// A repair that runs out of expansions while what is left of the UAV's path crosses new
/// no-fly cells: with a budget that a full riskA* replan from the predicted pose fits in and
/// the configured method does not, the UAV gets that full replan (it kept its old path,
/// through the new cells). On this uniform map D* Lite's heuristic is nearly exact (its
/// weight is the map's smallest risk-cost), so for D* Lite the UAVs plan with k = 3: a
/// greedier riskA*, whose full replan then needs fewer expansions than D* Lite's search.
#[test]
fn a_failed_repair_across_new_no_fly_cells_falls_back_to_a_full_replan() {
    for (kind, k) in [(RepairKind::Borderland, 0.75), (RepairKind::Dstarlite, 3.0)] {
        let what = format!("{kind:?}");
        let m0 = map();
        let mut m = m0.clone();
        let diff = m.apply(&wall(&m0)).unwrap();
        let (pos, goal) = (Point::new(60.0, 205.0), Point::new(385.0, 205.0));
        let full = full_replan_expansions_k(&m, pos, goal, k);
        // Without a budget the configured method repairs A with more expansions than that.
        let mut calm = abc_fleet_k(kind, 1, &m0, k);
        let calm_ups = calm.on_map_change(&m, &diff, &At(0.0));
        assert_eq!(calm_ups[0].uav_id, id("a"), "{what}");
        assert_eq!(calm_ups[0].reason, method_reason(kind), "{what}");
        assert!(
            calm_ups[0].path.metrics.expanded > full,
            "{what}: the configured repair ({} expansions) must need more than the full replan ({full})",
            calm_ups[0].path.metrics.expanded
        );
        let mut fleet = abc_fleet_k(kind, 1, &m0, k);
        fleet.cfg.max_expansions = full;
        let old_a = fleet.held(&id("a")).unwrap().path.waypoints.clone();
        assert!(!planning::path_is_clear(&m.grid, &old_a), "{what}");
        let ups = fleet.on_map_change(&m, &diff, &At(0.0));
        let a = ups
            .iter()
            .find(|u| u.uav_id == id("a"))
            .unwrap_or_else(|| panic!("{what}: A keeps its old path: {ups:?}"));
        assert_eq!(a.revision, 4, "{what}");
        assert_eq!(a.reason, PathReason::RepairedFull, "{what}");
        assert_eq!(a.path.metrics.expanded, full, "{what}");
        assert_eq!(a.path.waypoints[0], pos, "{what}");
        assert_eq!(a.path.waypoints.last().copied(), Some(goal), "{what}");
        assert!(
            planning::path_is_clear(&m.grid, &a.path.waypoints),
            "{what}"
        );
        let held_a = fleet.held(&id("a")).unwrap();
        assert_eq!((held_a.revision, held_a.holding), (4, false), "{what}");
        assert_eq!(held_a.path, a.path, "{what}");
        assert_no_uav_keeps_a_blocked_path(&fleet, &m, &what);
        // C is far from the wall: untouched.
        assert_eq!(fleet.held(&id("c")).unwrap().revision, 3, "{what}");
    }
}

/// A budget too small for any search: the configured repair fails, the full replan fails
/// too, and the UAVs whose paths cross the new no-fly cells hold at their predicted pose
/// (they kept their old paths); the next change, with the budget back, replans them.
#[test]
fn a_failed_repair_and_full_replan_hold_the_uav_until_the_next_change() {
    for kind in [
        RepairKind::Borderland,
        RepairKind::Dstarlite,
        RepairKind::Riskastar,
    ] {
        let what = format!("{kind:?}");
        let mut m = map();
        let mut fleet = abc_fleet(kind, 1, &m);
        fleet.cfg.max_expansions = 10;
        let diff = m.apply(&panic_block(&m)).unwrap();
        let ups = fleet.on_map_change(&m, &diff, &At(0.0));
        assert_eq!(
            revisions_and_reasons(&ups),
            [("a", 4, PathReason::NoPath), ("b", 5, PathReason::NoPath)],
            "{what}"
        );
        // A at its predicted position, B (no state yet) where its path starts.
        assert_eq!(ups[0].path.waypoints, [Point::new(60.0, 205.0)], "{what}");
        assert_eq!(ups[1].path.waypoints, [Point::new(15.0, 165.0)], "{what}");
        for u in ["a", "b"] {
            assert!(fleet.held(&id(u)).unwrap().holding, "{what} {u}");
        }
        assert_eq!(fleet.held(&id("c")).unwrap().revision, 3, "{what}");
        assert_no_uav_keeps_a_blocked_path(&fleet, &m, &what);
        // Still no budget: the holding UAVs go on holding, without a new revision.
        let diff = m.apply(&block(&m, 2, 38, 1, 1)).unwrap();
        assert!(
            fleet.on_map_change(&m, &diff, &At(0.0)).is_empty(),
            "{what}"
        );
        // With the budget back, the next change replans both.
        fleet.cfg.max_expansions = u64::MAX;
        let diff = m.apply(&block(&m, 3, 38, 1, 1)).unwrap();
        let ups = fleet.on_map_change(&m, &diff, &At(0.0));
        assert_eq!(
            revisions_and_reasons(&ups),
            [
                ("a", 6, PathReason::RepairedFull),
                ("b", 7, PathReason::RepairedFull)
            ],
            "{what}"
        );
        for u in &ups {
            assert!(
                planning::path_is_clear(&m.grid, &u.path.waypoints),
                "{what}"
            );
            assert!(!fleet.held(&u.uav_id).unwrap().holding, "{what}");
        }
    }
}

/// A failed repair of a path the change touches (its risk went up) but that enters no
/// no-fly cell, the curve ahead keeping its room: the UAV keeps its path, without a new
/// revision. New no-fly cells elsewhere do not matter.
#[test]
fn a_failed_repair_keeps_a_path_that_is_still_clear() {
    for kind in [
        RepairKind::Borderland,
        RepairKind::Dstarlite,
        RepairKind::Riskastar,
    ] {
        let what = format!("{kind:?}");
        let m0 = map();
        let calm_fleet = |m: &VersionedMap, max_expansions: u64| {
            let mut fleet = Fleet::new(
                FleetConfig {
                    repair: kind,
                    max_expansions,
                    ..cfg()
                },
                0,
            );
            // Smoothed: the curve ahead is checked too.
            let mut r = request("a", 15.0, 205.0, 385.0, 205.0);
            r.options.turn_radius_m = Some(15.0);
            plan_and_hold(&mut fleet, m, &r);
            assert!(fleet.held(&id("a")).unwrap().path.trajectory.is_some());
            fleet
        };
        // Risk 0.8 (flyable) over columns 18..22, rows 15..25, across A's path, and no-fly
        // cells at columns 30..32, rows 36..38, far from it.
        let d = MapDelta {
            epoch: m0.epoch,
            base_version: m0.version,
            version: m0.version + 1,
            patches: vec![
                Patch {
                    x0: 18,
                    y0: 15,
                    width: 4,
                    height: 10,
                    values: vec![0.8; 40],
                },
                Patch {
                    x0: 30,
                    y0: 36,
                    width: 3,
                    height: 3,
                    values: vec![1.0; 9],
                },
            ],
        };
        let mut m = m0.clone();
        let diff = m.apply(&d).unwrap();
        // With its budget the method goes round the riskier cells: the change touches A.
        let mut calm = calm_fleet(&m0, u64::MAX);
        let old = calm.held(&id("a")).unwrap().path.waypoints.clone();
        let calm_ups = calm.on_map_change(&m, &diff, &At(0.0));
        assert_eq!(calm_ups.len(), 1, "{what}: {calm_ups:?}");
        assert_ne!(calm_ups[0].path.waypoints, old, "{what}");
        // Ten expansions: the repair fails, and the old path, still clear, stays.
        let mut fleet = calm_fleet(&m0, 10);
        let before = fleet.held(&id("a")).unwrap().clone();
        assert!(planning::path_is_clear(&m.grid, &before.path.waypoints));
        let ups = fleet.on_map_change(&m, &diff, &At(0.0));
        assert!(ups.is_empty(), "{what}: {ups:?}");
        let after = fleet.held(&id("a")).unwrap();
        assert_eq!(
            (after.revision, &after.path, after.holding),
            (before.revision, &before.path, false),
            "{what}"
        );
    }
}

/// A failed repair where the polyline ahead is still clear but the held curve now crosses
/// a new no-fly cell (off the polyline, inside a rounded corner): the path is not kept.
/// With ten expansions the repair and the full replan fail and the UAV holds. (A failed
/// repair followed by a full replan that succeeds is tested above, on a path whose polyline
/// is blocked: here D* Lite's repair is a short search, and no budget lets the full replan
/// through while stopping it.)
#[test]
fn a_failed_repair_does_not_keep_a_curve_that_crosses_new_no_fly_cells() {
    let m0 = map();
    let (pts, traj) = corner(&m0, 30.0);
    let under_curve = under_curve_off_polyline(&m0, &pts, &traj);
    let mut m = m0.clone();
    let diff = m
        .apply(&block(&m0, under_curve.x, under_curve.y, 1, 1))
        .unwrap();
    assert!(planning::path_is_clear(&m.grid, &pts));
    assert!(!traj.is_clear(&m.grid));
    let start = pts[0];
    // Without a budget D* Lite repairs it itself.
    let mut calm = Fleet::new(
        FleetConfig {
            repair: RepairKind::Dstarlite,
            ..cfg()
        },
        0,
    );
    hold_corner(&m0, &mut calm, 30.0);
    let calm_ups = calm.on_map_change(&m, &diff, &At(0.0));
    assert_eq!(calm_ups.len(), 1, "{calm_ups:?}");
    assert_eq!(calm_ups[0].reason, PathReason::RepairedDstarLite);
    assert!(calm_ups[0].path.metrics.expanded > 10, "{calm_ups:?}");
    let t = calm_ups[0].path.trajectory.as_ref().expect("smoothed");
    assert!(t.is_clear(&m.grid));
    for kind in [RepairKind::Dstarlite, RepairKind::Riskastar] {
        let what = format!("{kind:?}");
        let mut fleet = Fleet::new(
            FleetConfig {
                repair: kind,
                max_expansions: 10,
                ..cfg()
            },
            0,
        );
        hold_corner(&m0, &mut fleet, 30.0);
        let ups = fleet.on_map_change(&m, &diff, &At(0.0));
        assert_eq!(ups.len(), 1, "{what}: {ups:?}");
        assert_eq!(
            (ups[0].revision, ups[0].reason),
            (2, PathReason::NoPath),
            "{what}"
        );
        assert!(fleet.held(&id("a")).unwrap().holding, "{what}");
        assert_eq!(ups[0].path.waypoints, [start], "{what}");
    }
}

/// A clock that moves on by a nanosecond at every read, so that a deadline of zero
/// seconds stops a search at its first deadline check (after 1024 expansions), while the
/// predicted poses move by a negligible 1e-8 m.
struct Ticking(std::sync::atomic::AtomicU64);
impl Clock for Ticking {
    fn now_s(&self) -> f64 {
        let n = self.0.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        n as f64 * 1e-9
    }
}

/// Repairs stopped by the deadline, not by the expansion budget: on a map big enough that
/// every method and the full replan need more than 1024 expansions round a long wall, a
/// zero repair timeout stops the configured repair and then the full replan at their first
/// deadline check, and the UAV holds at its predicted pose instead of keeping a path
/// through the wall; a UAV the wall does not touch keeps its path. With a clock that does
/// not move, the same change repairs it (so the hold is the deadline's doing), and after
/// a hold the next change with time to spare replans it.
#[test]
fn a_repair_stopped_by_its_deadline_never_keeps_a_blocked_path() {
    // 120 x 120 cells of 10 m, risk 0.2; the wall: columns 58..62, rows 2..118.
    let m0 = VersionedMap::new(RiskGrid::uniform(120, 120, 10.0, 0.2).unwrap(), 1, 1);
    let wall = block(&m0, 58, 2, 4, 116);
    for kind in [
        RepairKind::Borderland,
        RepairKind::Dstarlite,
        RepairKind::Riskastar,
    ] {
        let what = format!("{kind:?}");
        let fleet_on = |m: &VersionedMap, timeout_s: f64| {
            let mut fleet = Fleet::new(
                FleetConfig {
                    repair: kind,
                    repair_timeout_s: timeout_s,
                    ..cfg()
                },
                0,
            );
            plan_and_hold(&mut fleet, m, &request("a", 15.0, 605.0, 1185.0, 605.0));
            // "c" flies along the bottom row, under the wall's end.
            plan_and_hold(&mut fleet, m, &request("c", 15.0, 5.0, 1185.0, 5.0));
            fleet
        };
        let mut m = m0.clone();
        let diff = m.apply(&wall).unwrap();
        // A clock that stands still: A is repaired, with more than 1024 expansions.
        let mut calm = fleet_on(&m0, 0.0);
        let calm_ups = calm.on_map_change(&m, &diff, &At(0.0));
        assert_eq!(revisions(&calm_ups), [("a", 3)], "{what}");
        assert_ne!(calm_ups[0].reason, PathReason::NoPath, "{what}");
        assert!(
            calm_ups[0].path.metrics.expanded > 1024,
            "{what}: {} expansions do not reach a deadline check",
            calm_ups[0].path.metrics.expanded
        );
        let full = full_replan_expansions(&m, Point::new(15.0, 605.0), Point::new(1185.0, 605.0));
        assert!(full > 1024, "{what}: the full replan needs only {full}");
        // The clock moves and the timeout is zero: the repair and the full replan stop.
        let mut fleet = fleet_on(&m0, 0.0);
        let old_a = fleet.held(&id("a")).unwrap().path.waypoints.clone();
        assert!(!planning::path_is_clear(&m.grid, &old_a), "{what}");
        let clock = Ticking(std::sync::atomic::AtomicU64::new(0));
        let ups = fleet.on_map_change(&m, &diff, &clock);
        assert_eq!(
            revisions_and_reasons(&ups),
            [("a", 3, PathReason::NoPath)],
            "{what}"
        );
        let hold_at = ups[0].path.waypoints[0];
        assert_eq!(ups[0].path.waypoints.len(), 1, "{what}");
        assert!(
            hold_at.dist(Point::new(15.0, 605.0)) < 1e-6,
            "{what}: {hold_at:?}"
        );
        let a = fleet.held(&id("a")).unwrap();
        assert!(a.holding, "{what}");
        assert_eq!(fleet.held(&id("c")).unwrap().revision, 2, "{what}");
        assert_no_uav_keeps_a_blocked_path(&fleet, &m, &what);
        // Time to spare again: the next change replans the holding UAV in full.
        fleet.cfg.repair_timeout_s = 10.0;
        let diff = m.apply(&block(&m, 100, 100, 1, 1)).unwrap();
        let ups = fleet.on_map_change(&m, &diff, &At(0.0));
        assert_eq!(
            revisions_and_reasons(&ups),
            [("a", 4, PathReason::RepairedFull)],
            "{what}"
        );
        assert!(
            planning::path_is_clear(&m.grid, &ups[0].path.waypoints),
            "{what}"
        );
        assert!(!fleet.held(&id("a")).unwrap().holding, "{what}");
    }
}

/// The repair threads hand their results over in batches: every job runs once, and its
/// result reaches `apply` exactly once and in job order, for any number of jobs (batches
/// that fill up, batches left half full at the end, no jobs) and threads, with jobs of
/// uneven length so that the threads' batches interleave.
#[test]
fn results_reach_apply_once_each_in_job_order() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    for threads in [2, 3] {
        for n in [0usize, 1, 2, 7, 31, 32, 33, 200] {
            let jobs: Vec<usize> = (0..n).collect();
            let runs: Vec<AtomicUsize> = (0..n).map(|_| AtomicUsize::new(0)).collect();
            let mut wss: Vec<RepairWorkspace> =
                (0..threads).map(|_| RepairWorkspace::default()).collect();
            let work = |_: &mut RepairWorkspace, j: &usize| {
                runs[*j].fetch_add(1, Ordering::Relaxed);
                // Every seventh job takes longer than the others.
                if j % 7 == 3 {
                    std::thread::sleep(std::time::Duration::from_micros(300));
                }
                j * 10
            };
            let mut seen = Vec::new();
            run_in_order(&mut wss, &jobs, &work, &mut |i, r| seen.push((i, r)));
            let want: Vec<(usize, usize)> = (0..n).map(|i| (i, i * 10)).collect();
            assert_eq!(seen, want, "{threads} threads, {n} jobs");
            let runs: Vec<usize> = runs.iter().map(|r| r.load(Ordering::Relaxed)).collect();
            assert!(
                runs.iter().all(|&r| r == 1),
                "{threads} threads, {n} jobs: runs {runs:?}"
            );
        }
    }
}
