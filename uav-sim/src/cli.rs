//! The command line: `uav-sim run` (a fleet against a running publisher and planner) and
//! the options shared with `uav-sim demo`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use common::wire::{Keys, WireEncoding};
use planner_service::net::{self, ZenohArgs};

use crate::clock::Clock;
use crate::failsafe::FailsafeConfig;
use crate::follower::FollowerConfig;
use crate::kinematics::UavParams;
use crate::output;
use crate::replay::write_output;
use crate::sim::{FleetOutcome, MissionSource, SimConfig, missions_from_file, run_fleet};
use crate::uav::UavConfig;

/// Options of the simulated UAVs and the simulation (shared by `run` and `demo`).
#[derive(Debug, Clone, clap::Args)]
pub struct FlightArgs {
    /// Cruise speed, m/s.
    #[arg(long, default_value_t = UavParams::default().speed_mps)]
    pub speed_mps: f64,
    /// Minimum turn radius, m.
    #[arg(long, default_value_t = UavParams::default().min_turn_radius_m)]
    pub turn_radius_m: f64,
    /// Dubins radius asked of the planner, m (default: twice --turn-radius-m; the planner's
    /// fallback radius should not go below --turn-radius-m).
    #[arg(long)]
    pub plan_turn_radius_m: Option<f64>,
    /// Integration steps per simulated second.
    #[arg(long, default_value_t = 50.0)]
    pub rate_hz: f64,
    /// State messages per simulated second.
    #[arg(long, default_value_t = 10.0)]
    pub state_rate_hz: f64,
    /// Planner silence (simulated s) that triggers the link-loss failsafe.
    #[arg(long, default_value_t = FailsafeConfig::default().link_timeout_s)]
    pub link_timeout_s: f64,
    /// Loitering time (simulated s) after which a UAV lands.
    #[arg(long, default_value_t = FailsafeConfig::default().land_after_s)]
    pub land_after_s: f64,
    /// Waiting time on the ground for a first plan (simulated s) before giving up.
    #[arg(long, default_value_t = FailsafeConfig::default().max_plan_wait_s)]
    pub max_plan_wait_s: f64,
    /// Stop the whole run after this much simulated time.
    #[arg(long, default_value_t = 3600.0)]
    pub max_sim_time_s: f64,
    /// Send plan requests and states as JSON instead of bincode.
    #[arg(long)]
    pub json: bool,
    /// Key prefix.
    #[arg(long, default_value = common::wire::keys::DEFAULT_PREFIX)]
    pub prefix: String,
}

impl FlightArgs {
    /// The UAV configuration these options describe.
    pub fn uav_config(&self) -> anyhow::Result<UavConfig> {
        let params = UavParams {
            speed_mps: self.speed_mps,
            min_turn_radius_m: self.turn_radius_m,
        };
        params.validate().context("--speed-mps / --turn-radius-m")?;
        for (flag, v) in [
            ("--rate-hz", self.rate_hz),
            ("--state-rate-hz", self.state_rate_hz),
            ("--link-timeout-s", self.link_timeout_s),
            ("--land-after-s", self.land_after_s),
            ("--max-plan-wait-s", self.max_plan_wait_s),
            ("--max-sim-time-s", self.max_sim_time_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                anyhow::bail!("{flag} = {v}: must be a positive number");
            }
        }
        let d = UavConfig::default();
        Ok(UavConfig {
            params,
            follower: FollowerConfig {
                lookahead_m: params.min_turn_radius_m,
                ..d.follower
            },
            failsafe: FailsafeConfig {
                link_timeout_s: self.link_timeout_s,
                land_after_s: self.land_after_s,
                max_plan_wait_s: self.max_plan_wait_s,
                ..d.failsafe
            },
            rate_hz: self.rate_hz,
            guard_distance_m: 6.0 * params.min_turn_radius_m,
            ..d
        })
    }

    /// A simulation config for `missions` on `clock`.
    pub fn sim_config(&self, missions: MissionSource, clock: Clock) -> anyhow::Result<SimConfig> {
        let uav = self.uav_config()?;
        let mut cfg = SimConfig::new(missions, clock);
        cfg.keys = Keys::new(&self.prefix).context("--prefix")?;
        cfg.plan_options.turn_radius_m = Some(
            self.plan_turn_radius_m
                .unwrap_or(2.0 * uav.params.min_turn_radius_m),
        );
        cfg.uav = uav;
        cfg.state_rate_hz = self.state_rate_hz;
        cfg.max_sim_time_s = self.max_sim_time_s;
        cfg.encoding = if self.json {
            WireEncoding::Json
        } else {
            WireEncoding::Bincode
        };
        Ok(cfg)
    }
}

/// `uav-sim run`: fly a fleet against a running publisher and planner.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub flight: FlightArgs,
    /// Missions TOML file (`[[mission]]` tables); without it, `--count` missions are
    /// generated from `--seed`.
    #[arg(long, value_name = "FILE.toml")]
    pub missions: Option<PathBuf>,
    /// Number of generated missions.
    #[arg(long, default_value_t = 3)]
    pub count: usize,
    /// Seed of the generated missions.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Smallest start-goal distance of generated missions, m.
    #[arg(long, default_value_t = 800.0)]
    pub min_distance_m: f64,
    /// Simulated seconds per real second.
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
    /// Output folder for summary.json, replay.html and final.svg.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Prints the table, writes the output folder, and maps the outcome to an exit code:
/// 0 when every UAV reached its goal without a no-fly violation, 1 otherwise.
pub fn report(
    outcome: &FleetOutcome,
    out: Option<&Path>,
    title: &str,
    seed: Option<u64>,
    time_scale: Option<f64>,
    tweak: impl FnOnce(&mut crate::replay::Replay),
) -> anyhow::Result<ExitCode> {
    let summary = output::summary(outcome, seed, time_scale);
    print!("{}", summary.table());
    if let Some(dir) = out {
        let mut replay = output::replay(outcome, title)?;
        tweak(&mut replay);
        write_output(dir, &summary, &replay)?;
        println!(
            "wrote {0}/summary.json, {0}/replay.html and {0}/final.svg",
            dir.display()
        );
    }
    Ok(if outcome.all_ok() {
        ExitCode::SUCCESS
    } else {
        eprintln!("uav-sim: not every UAV reached its goal without a no-fly violation");
        ExitCode::FAILURE
    })
}

/// Most generated missions in one run: the planner's default fleet limit (`max_uavs`).
/// A million simulated UAVs filled gigabytes and never finished.
const MAX_GENERATED: usize = 10_000;

/// Checks the flags of generated missions. A NaN or infinite distance can never be met, and
/// the generator would search for missions forever.
fn check_generated(count: usize, min_distance_m: f64) -> anyhow::Result<()> {
    if count == 0 || count > MAX_GENERATED {
        anyhow::bail!("--count {count}: must be from 1 to {MAX_GENERATED}");
    }
    if !(min_distance_m.is_finite() && min_distance_m >= 0.0) {
        anyhow::bail!("--min-distance-m {min_distance_m}: must be a finite number of metres >= 0");
    }
    Ok(())
}

/// Runs `uav-sim run`.
pub async fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    let missions = match &args.missions {
        Some(p) => MissionSource::List(missions_from_file(p)?),
        None => {
            check_generated(args.count, args.min_distance_m)?;
            MissionSource::Generate {
                count: args.count,
                seed: args.seed,
                min_distance_m: args.min_distance_m,
            }
        }
    };
    let clock = Clock::scaled(args.time_scale).context("--time-scale")?;
    let cfg = args.flight.sim_config(missions, clock)?;
    let session = net::open(args.zenoh.to_config()?).await?;
    let shutdown = net::shutdown_on_signal();
    let outcome = run_fleet(session.clone(), cfg, shutdown).await;
    let _ = session.close().await;
    let outcome = outcome?;
    report(
        &outcome,
        args.out.as_deref(),
        "uav-sim run",
        args.missions.is_none().then_some(args.seed),
        Some(args.time_scale),
        |_| {},
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_missions_need_a_sane_count_and_distance() {
        assert!(check_generated(3, 800.0).is_ok());
        assert!(check_generated(MAX_GENERATED, 0.0).is_ok());
        for (count, d, want) in [
            (0, 800.0, "--count 0: must be from 1 to 10000"),
            (1_000_000, 800.0, "--count 1000000: must be from 1 to 10000"),
            (
                1,
                f64::NAN,
                "--min-distance-m NaN: must be a finite number of metres >= 0",
            ),
            (
                1,
                -1.0,
                "--min-distance-m -1: must be a finite number of metres >= 0",
            ),
        ] {
            assert_eq!(check_generated(count, d).unwrap_err().to_string(), want);
        }
    }
}
