//! Swaps: a launch file's `[[swap]]`, the roles that can be swapped, and the plan a new
//! instance runs (`--set KEY=VALUE` merged into the role's section).

use super::*;

/// A component swap: a new instance of `role` with its section changed as given replaces the
/// running one, make before break (it starts, warms up on the live inputs for `warmup_s`, then
/// the consumers switch to it at the cycle of `at_s`, and the old instance exits). The same
/// fields as `twip swap` takes on the command line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwapConfig {
    /// Simulated time of the switch, s (scheduled swaps only; `twip swap` switches as soon as
    /// the new instance is warm).
    #[serde(default)]
    pub at_s: f64,
    /// sensor, estimator or controller.
    pub role: Role,
    #[serde(default)]
    pub implementation: Option<Implementation>,
    /// The controller's law (controller only).
    #[serde(default)]
    pub law: Option<LawKind>,
    /// An external program for the role instead of a built-in.
    #[serde(default)]
    pub executable: Option<PathBuf>,
    #[serde(default)]
    pub args: Vec<String>,
    /// Fields of the role's section to change, as in the launch file (dotted keys for its
    /// sub-tables: `"lqr.max_torque_nm" = 2.0`).
    #[serde(default)]
    pub set: toml::Table,
    /// How long the new instance runs on the live inputs before the switch, s.
    #[serde(default = "default_warmup")]
    pub warmup_s: f64,
}

fn default_warmup() -> f64 {
    0.1
}

/// The refusal of a swap of a role the graph says may not be swapped, with the roles that may.
pub fn not_swappable(role: Role) -> Option<String> {
    let why = graph::node(role).not_swappable?;
    let swappable: Vec<&str> = graph::GRAPH
        .iter()
        .filter(|n| n.not_swappable.is_none())
        .map(|n| n.name)
        .collect();
    Some(format!(
        "{} cannot be swapped: {why}; swappable: {}",
        role.name(),
        swappable.join(", ")
    ))
}

/// Merges `set` into `into`: sub-tables recursively, anything else replaced; a key with dots
/// (`"lqr.max_torque_nm"`) is a path into sub-tables.
pub(crate) fn merge_table(into: &mut toml::Table, set: &toml::Table) {
    for (k, v) in set {
        let mut path: Vec<&str> = k.split('.').map(str::trim).collect();
        let last = path.pop().unwrap_or_default();
        let mut t = &mut *into;
        for p in path {
            let e = t
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            if !e.is_table() {
                *e = toml::Value::Table(toml::Table::new());
            }
            t = e.as_table_mut().expect("just made a table");
        }
        match (t.get_mut(last), v) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge_table(a, b),
            _ => {
                t.insert(last.to_string(), v.clone());
            }
        }
    }
}

/// Parses `KEY=VALUE` as the launch file would read `KEY = VALUE` (a bare word that is not
/// TOML is taken as a string: `law=pid`).
pub fn parse_set(arg: &str) -> std::result::Result<toml::Table, String> {
    let (k, v) = arg
        .split_once('=')
        .ok_or_else(|| format!("`{arg}`: expected KEY=VALUE (e.g. lqr.max_torque_nm=2.0)"))?;
    let (k, v) = (k.trim(), v.trim());
    if k.is_empty() {
        return Err(format!("`{arg}`: the key is empty"));
    }
    let value: toml::Value = match toml::from_str::<toml::Table>(&format!("x = {v}")) {
        Ok(mut t) => t.remove("x").expect("parsed one key"),
        Err(_) => toml::Value::String(v.to_string()),
    };
    let mut t = toml::Table::new();
    t.insert(k.to_string(), value);
    Ok(t)
}

pub(crate) fn section_table<T: Serialize>(section: &T) -> toml::Table {
    toml::Table::try_from(section).expect("a role section always serialises")
}

pub(crate) fn from_table<T: serde::de::DeserializeOwned>(
    role: Role,
    t: toml::Table,
) -> std::result::Result<T, String> {
    T::deserialize(toml::Value::Table(t)).map_err(|e| {
        format!(
            "[{}]: {}",
            role.name(),
            e.to_string().trim().replace('\n', " ")
        )
    })
}

impl Plan {
    /// The plan a swap's new instance runs: this plan with the role's section changed as the
    /// swap says, validated like a launch file (and, for a controller, its law designed), so a
    /// bad swap is refused before anything starts.
    pub fn with_swap(&self, sw: &SwapConfig) -> std::result::Result<Plan, String> {
        if let Some(refusal) = not_swappable(sw.role) {
            return Err(refusal);
        }
        let mut t = self.launch.section_table(sw.role);
        if let Some(i) = sw.implementation {
            t.insert("implementation".into(), i.name().into());
        }
        if let Some(l) = sw.law {
            if sw.role != Role::Controller {
                return Err(format!(
                    "--law is the controller's; {} has no law",
                    sw.role.name()
                ));
            }
            t.insert("law".into(), l.name().into());
            // A law names the real controller.
            if sw.implementation.is_none() {
                t.insert("implementation".into(), "real".into());
            }
        }
        match &sw.executable {
            Some(exe) => {
                t.insert("executable".into(), exe.display().to_string().into());
                t.insert(
                    "args".into(),
                    toml::Value::Array(sw.args.iter().map(|a| a.as_str().into()).collect()),
                );
            }
            None if sw.implementation.is_some() || sw.law.is_some() => {
                // A built-in replaces an external program.
                t.remove("executable");
                t.insert("args".into(), toml::Value::Array(vec![]));
            }
            None => {}
        }
        merge_table(&mut t, &sw.set);
        let mut plan = self.clone();
        plan.launch.set_section(sw.role, t)?;
        // A key the new instance would not read changes nothing: refused, so that a user
        // who set `lqr.max_state` on a pole-placement controller learns it did nothing.
        for key in sw.set.keys() {
            if let Some(why) = plan.unread_key(sw.role, key) {
                return Err(format!("{key}: {why}"));
            }
        }
        plan.launch.validate().map_err(|problems| {
            problems
                .iter()
                .map(|p| format!("{}: {}", p.field(), p.message))
                .collect::<Vec<_>>()
                .join("; ")
        })?;
        if let Some(exe) = plan.section(sw.role).executable() {
            let path = plan.resolve_path(exe);
            if !path.is_file() {
                return Err(format!("executable `{}` does not exist", path.display()));
            }
        }
        if sw.role == Role::Controller && plan.launch.controller.executable.is_none() {
            let law = crate::controller::build_law(&plan).map_err(|e| match e {
                Error::Model(m) => format!(
                    "[controller.{}]: {m}{}",
                    plan.launch.controller.law.name(),
                    crate::controller::rate_note(&plan).unwrap_or_default()
                ),
                other => other.to_string(),
            })?;
            // While the robot drives, the new law must drive too (refused here, with why,
            // not by a component that exits during start-up).
            crate::controller::drive_law(&plan, law.as_ref()).map_err(|e| e.to_string())?;
        }
        Ok(plan)
    }

    /// Why the role's section as this plan has it does not read `key` (a dotted path of
    /// `--set`), or None when it does: a law's table read by another law, the desktop
    /// sensor's settings on the real one, one estimator's tuning on another. An external
    /// program reads what it likes: nothing is refused for it.
    pub fn unread_key(&self, role: Role, key: &str) -> Option<String> {
        if self.section(role).executable().is_some() {
            return None;
        }
        let first = key.split('.').next().unwrap_or(key).trim();
        match role {
            Role::Controller => {
                let c = &self.launch.controller;
                let law = c.law.name();
                let real = c.implementation == Implementation::Real;
                if LawKind::ALL.iter().any(|l| l.name() == first) {
                    if !real {
                        return Some(format!(
                            "[controller.{first}] is read by the real controller only; this one is the mock (its [controller.script])"
                        ));
                    }
                    if first != law {
                        return Some(format!(
                            "[controller.{first}] is read by law = \"{first}\" only; this controller runs law = \"{law}\" (add --law {first})"
                        ));
                    }
                }
                // [controller.excitation] is added to any controller's command, the mock's too.
                (first == "script" && real).then(|| format!(
                    "[controller.script] is read by the mock controller only; this one is real (law = \"{law}\"): add --impl mock"
                ))
            }
            Role::Estimator => {
                let e = &self.launch.estimator;
                let kind = e.kind;
                // The mock passes the true state through: no estimator's tuning is read (its
                // fault checks, toggles and signal path are the stage's, and are).
                let tuning = [
                    "kind",
                    "process_noise_torque_nm",
                    "accel_tilt_std_rad",
                    "design_model",
                    "gyro_bias",
                    "tilt_bias",
                    "complementary",
                ];
                if e.implementation == Implementation::Mock {
                    return tuning.contains(&first).then(|| {
                        "an estimator's tuning; the mock estimator passes the true state through: add --impl real".to_string()
                    });
                }
                let read_by: &[EstimatorKind] = match first {
                    "process_noise_torque_nm" | "accel_tilt_std_rad" | "design_model" => &[
                        EstimatorKind::FullStateKalman,
                        EstimatorKind::FullStateBiasKalman,
                    ],
                    "gyro_bias" => &[
                        EstimatorKind::FullStateBiasKalman,
                        EstimatorKind::TiltBiasKalman,
                    ],
                    "tilt_bias" => &[EstimatorKind::TiltBiasKalman],
                    "complementary" => &[EstimatorKind::Complementary],
                    _ => return None,
                };
                (!read_by.contains(&kind)).then(|| {
                    format!(
                        "read by kind = {} only; this estimator is kind = \"{}\" (add --set kind=…)",
                        read_by
                            .iter()
                            .map(|k| format!("\"{}\"", k.name()))
                            .collect::<Vec<_>>()
                            .join(" or "),
                        kind.name()
                    )
                })
            }
            Role::Sensor => {
                let s = &self.launch.sensor;
                let desktop = [
                    "noise_scale",
                    "gyro_bias_rad_s",
                    "gyro_bias_walk_rad_s_sqrt_s",
                    "fault",
                ];
                match s.implementation {
                    Implementation::Real if desktop.contains(&first) => Some(
                        "a setting of the desktop sensor (the mock); the real sensor reads the robot's devices".into(),
                    ),
                    Implementation::Mock if ["iio", "encoders"].contains(&first) => Some(
                        "the real sensor's wiring; the desktop sensor (the mock) reads the simulator".into(),
                    ),
                    _ => None,
                }
            }
            _ => None,
        }
    }

    /// One line on what provides a role in this plan: `real (lqr)`, `mock`, `exe PATH`.
    pub fn describe_role(&self, role: Role) -> String {
        let sec = self.section(role);
        if let Some(exe) = sec.executable() {
            return format!("exe {}", exe.display());
        }
        match (role, sec.implementation()) {
            (Role::Controller, Implementation::Real) => {
                format!("real ({})", self.launch.controller.law.name())
            }
            (Role::Estimator, Implementation::Real) => {
                format!("real ({})", self.launch.estimator.kind.name())
            }
            (_, i) => i.name().into(),
        }
    }

    /// Cycle k of simulated time t.
    pub fn cycle_at(&self, t_s: f64) -> u64 {
        (t_s * self.launch.run.rate_hz).round().max(0.0) as u64
    }

    /// Cycles of a duration, at least 1.
    pub fn cycles_of(&self, d_s: f64) -> u64 {
        ((d_s * self.launch.run.rate_hz).round() as u64).max(1)
    }
}

impl SwapConfig {
    /// A swap as `twip swap` asks for it: `implementation` is `mock`, `real` or a program's
    /// path, `law` a law's name, `set` KEY=VALUE arguments; each checked, so that a mistyped
    /// argument is refused before the launcher is asked.
    pub fn from_args(
        role: &str,
        implementation: Option<&str>,
        law: Option<&str>,
        sets: &[String],
        warmup_s: f64,
    ) -> std::result::Result<SwapConfig, String> {
        let role = Role::from_name(role).ok_or_else(|| {
            let swappable: Vec<&str> = graph::GRAPH
                .iter()
                .filter(|n| n.not_swappable.is_none())
                .map(|n| n.name)
                .collect();
            format!(
                "unknown role `{}`; swappable: {}",
                role,
                swappable.join(", ")
            )
        })?;
        let (implementation, executable) = match implementation {
            None => (None, None),
            Some("mock") => (Some(Implementation::Mock), None),
            Some("real") => (Some(Implementation::Real), None),
            Some(path) => {
                let p = std::path::Path::new(path);
                if !p.is_file() {
                    return Err(format!(
                        "--impl `{path}`: neither `mock`, `real` nor an executable file"
                    ));
                }
                (
                    None,
                    Some(p.canonicalize().map_err(|e| format!("{path}: {e}"))?),
                )
            }
        };
        let law = match law {
            None => None,
            Some(n) => Some(LawKind::from_name(n).ok_or_else(|| {
                format!(
                    "unknown law `{n}`; allowed: {}",
                    LawKind::ALL.map(|l| l.name()).join(", ")
                )
            })?),
        };
        let mut set = toml::Table::new();
        for s in sets {
            for (k, v) in parse_set(s)? {
                set.insert(k, v);
            }
        }
        if !(warmup_s.is_finite() && warmup_s > 0.0) {
            return Err(format!("--warmup must be > 0 s, got {}", warmup_s));
        }
        let spec = SwapConfig {
            at_s: 0.0,
            role,
            implementation,
            law,
            executable,
            args: vec![],
            set,
            warmup_s,
        };
        Ok(spec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(text: &str) -> Plan {
        Plan {
            launch_file: "x.toml".into(),
            base_dir: ".".into(),
            prefix: "t".into(),
            launch: LaunchFile::parse(text, "x.toml").unwrap(),
            params: twip_model::params::Params::thesis(),
            effects: Default::default(),
            run_dir: None,
        }
    }

    fn unread(text: &str, role: Role, keys: &[&str]) -> Vec<Option<String>> {
        let p = plan(&format!("[run]\nclock = \"lockstep\"\n{text}"));
        keys.iter().map(|k| p.unread_key(role, k)).collect()
    }

    /// Each refusal names why, and what every role reads is accepted: a law's own table, the
    /// excitation of any controller, the mock estimator's fault checks, the toggles, the
    /// supervision and rt tables of every role.
    #[test]
    fn a_key_the_new_instance_does_not_read_is_named_and_one_it_reads_is_not() {
        let c = unread(
            "[controller]\nlaw = \"pole_placement\"\n",
            Role::Controller,
            &[
                "lqr.max_state",
                "pole_placement.poles",
                "script.kind",
                "excitation.amplitude_nm",
                "torque_limit_nm",
                "supervision.max_restarts",
                "rt.priority",
            ],
        );
        assert!(
            c[0].as_deref()
                .unwrap()
                .contains("law = \"pole_placement\" (add --law lqr)")
        );
        assert!(c[2].as_deref().unwrap().contains("add --impl mock"));
        assert!(
            c[1].is_none() && c[3..].iter().all(Option::is_none),
            "{c:?}"
        );
        let mock = unread(
            "[controller]\nimplementation = \"mock\"\n",
            Role::Controller,
            &["lqr.max_state", "script.kind", "excitation.amplitude_nm"],
        );
        assert!(mock[0].as_deref().unwrap().contains("mock"));
        assert!(mock[1].is_none() && mock[2].is_none(), "{mock:?}");
        let e = unread(
            "",
            Role::Estimator,
            &[
                "tilt_bias.accel_tilt_std_rad",
                "complementary.cutoff_hz",
                "process_noise_torque_nm",
                "faults.go_safe_after",
                "measured.theta2",
                "gyro_filter.order",
            ],
        );
        assert!(
            e[0].as_deref().unwrap().contains("\"tilt_bias_kalman\""),
            "{e:?}"
        );
        assert!(
            e[1].is_some() && e[2..].iter().all(Option::is_none),
            "{e:?}"
        );
        let m = unread(
            "[estimator]\nimplementation = \"mock\"\n",
            Role::Estimator,
            &[
                "kind",
                "faults.go_safe_after",
                "measured.theta2",
                "supervision.on_failure",
            ],
        );
        assert!(
            m[0].as_deref().unwrap().contains("add --impl real"),
            "{m:?}"
        );
        assert!(m[1..].iter().all(Option::is_none), "{m:?}");
        let s = unread("", Role::Sensor, &["iio.device", "noise_scale", "fault"]);
        assert!(s[0].is_some() && s[1].is_none() && s[2].is_none(), "{s:?}");
    }
}
