//! The planner service's configuration: a TOML file, overridden by command-line flags, then
//! validated once into ready-made values (durations, key space) so that a bad setting fails
//! at start with the field's name, never inside a handler.

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, bail};
use common::wire::{Keys, keys::DEFAULT_PREFIX};
use serde::{Deserialize, Serialize};

/// How held paths are repaired when a delta raises the risk on them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum RepairKind {
    /// Local repair around the changed area (paper Alg. 3).
    #[default]
    Borderland,
    /// D* Lite, one incremental search per UAV.
    Dstarlite,
    /// A full riskA* replan from the predicted pose.
    Riskastar,
}

/// Everything the service reads from its TOML file. Units are in the names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Key prefix (`riskplan`).
    pub prefix: String,
    /// Node id for the liveliness token `<prefix>/alive/planner/<id>`; default from the
    /// Zenoh id.
    pub node_id: Option<String>,
    /// Plans computed at the same time (each on a blocking thread).
    pub max_concurrent_plans: usize,
    /// Time budget of one plan query, from its arrival (waiting for a slot included).
    pub plan_timeout_ms: u64,
    /// Expansion cap of one search.
    pub max_expansions: u64,
    pub repair_method: RepairKind,
    /// Time budget of one UAV's repair.
    pub repair_timeout_ms: u64,
    /// Dubins turn radius when a request does not give one; 0 = no smoothing.
    pub turn_radius_m: f64,
    /// Smallest radius the smoother may fall back to.
    pub min_turn_radius_m: f64,
    /// Latency assumed between our path update and the UAV acting on it: repairs start
    /// where the UAV will be after this long (plus the age of its last state).
    pub prediction_latency_ms: u64,
    /// A UAV whose liveliness token is gone is forgotten after this long.
    pub uav_grace_ms: u64,
    /// Timeout of one snapshot query.
    pub snapshot_timeout_ms: u64,
    /// Pause between failed snapshot attempts.
    pub resync_retry_ms: u64,
    /// Upper bound on tracked UAVs (memory bound against a flood of ids).
    pub max_uavs: usize,
    /// Let the repairs of one map change share their local searches and post-optimized
    /// stretches (`common::memo`): UAVs on the same streets are then repaired once. The
    /// paths are the same either way; `false` is for measuring what sharing saves.
    pub share_repairs: bool,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            prefix: DEFAULT_PREFIX.to_string(),
            node_id: None,
            max_concurrent_plans: 2,
            plan_timeout_ms: 5_000,
            max_expansions: 50_000_000,
            repair_method: RepairKind::Borderland,
            repair_timeout_ms: 2_000,
            turn_radius_m: 10.0,
            min_turn_radius_m: 2.5,
            prediction_latency_ms: 300,
            uav_grace_ms: 10_000,
            snapshot_timeout_ms: 15_000,
            resync_retry_ms: 1_000,
            max_uavs: 10_000,
            share_repairs: true,
        }
    }
}

/// The validated configuration.
#[derive(Debug, Clone)]
pub struct Settings {
    pub keys: Keys,
    pub node_id: Option<String>,
    pub max_concurrent_plans: usize,
    pub plan_timeout: Duration,
    pub max_expansions: u64,
    pub repair_method: RepairKind,
    pub repair_timeout: Duration,
    pub turn_radius_m: f64,
    pub min_turn_radius_m: f64,
    pub prediction_latency_s: f64,
    pub uav_grace_s: f64,
    pub snapshot_timeout: Duration,
    pub resync_retry: Duration,
    pub max_uavs: usize,
    pub share_repairs: bool,
}

impl PlannerConfig {
    /// Reads a TOML file; errors name the file (and toml names line, column and field).
    pub fn from_file(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading planner config {}", path.display()))?;
        toml::from_str(&text).with_context(|| format!("parsing planner config {}", path.display()))
    }

    /// Checks every field and builds the runtime values.
    pub fn validate(&self) -> anyhow::Result<Settings> {
        let keys = Keys::new(&self.prefix).context("field `prefix`")?;
        if let Some(id) = &self.node_id {
            keys.alive(common::wire::Role::Planner, id)
                .context("field `node_id`")?;
        }
        if self.max_concurrent_plans == 0 || self.max_concurrent_plans > 1024 {
            bail!(
                "field `max_concurrent_plans` = {}: must lie in 1..=1024",
                self.max_concurrent_plans
            );
        }
        for (name, v) in [
            ("plan_timeout_ms", self.plan_timeout_ms),
            ("repair_timeout_ms", self.repair_timeout_ms),
            ("snapshot_timeout_ms", self.snapshot_timeout_ms),
            ("resync_retry_ms", self.resync_retry_ms),
        ] {
            if v == 0 {
                bail!("field `{name}` = 0: must be a positive number of milliseconds");
            }
        }
        if self.max_expansions == 0 {
            bail!("field `max_expansions` = 0: must be positive");
        }
        if !(self.turn_radius_m.is_finite() && self.turn_radius_m >= 0.0) {
            bail!(
                "field `turn_radius_m` = {}: must be >= 0 metres (0 = no smoothing)",
                self.turn_radius_m
            );
        }
        if !(self.min_turn_radius_m.is_finite() && self.min_turn_radius_m > 0.0) {
            bail!(
                "field `min_turn_radius_m` = {}: must be a positive number of metres",
                self.min_turn_radius_m
            );
        }
        if self.max_uavs == 0 {
            bail!("field `max_uavs` = 0: must be positive");
        }
        Ok(Settings {
            keys,
            node_id: self.node_id.clone(),
            max_concurrent_plans: self.max_concurrent_plans,
            plan_timeout: Duration::from_millis(self.plan_timeout_ms),
            max_expansions: self.max_expansions,
            repair_method: self.repair_method,
            repair_timeout: Duration::from_millis(self.repair_timeout_ms),
            turn_radius_m: self.turn_radius_m,
            min_turn_radius_m: self.min_turn_radius_m,
            prediction_latency_s: self.prediction_latency_ms as f64 / 1000.0,
            uav_grace_s: self.uav_grace_ms as f64 / 1000.0,
            snapshot_timeout: Duration::from_millis(self.snapshot_timeout_ms),
            resync_retry: Duration::from_millis(self.resync_retry_ms),
            max_uavs: self.max_uavs,
            share_repairs: self.share_repairs,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_toml_is_strict() {
        PlannerConfig::default().validate().unwrap();
        let c: PlannerConfig =
            toml::from_str("repair_method = \"dstarlite\"\nturn_radius_m = 0.0\n").unwrap();
        assert_eq!(c.repair_method, RepairKind::Dstarlite);
        assert_eq!(c.max_concurrent_plans, 2);
        let e = toml::from_str::<PlannerConfig>("turn_radius = 3.0\n").unwrap_err();
        assert!(e.to_string().contains("turn_radius"), "{e}");
        let bad = PlannerConfig {
            max_concurrent_plans: 0,
            ..PlannerConfig::default()
        };
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains("max_concurrent_plans"), "{e}");
        let bad = PlannerConfig {
            prefix: "a/*".into(),
            ..PlannerConfig::default()
        };
        let e = format!("{:#}", bad.validate().unwrap_err());
        assert!(e.contains("prefix"), "{e}");
    }
}
