//! A config's identity: the hash of its canonical form, the config as a JSON tree (keys
//! sorted) with every field that holds its default left out. Adding a field with a default
//! therefore leaves the identity of every existing config as it was, and a default written
//! out gives the same identity as a default left out.

use serde_json::{Map, Value, json};

use crate::dagger::DaggerConfig;
use crate::dart::DartConfig;
use crate::experiment::{EvalSection, ExperimentConfig, PolicyConfig};
use crate::model::ModelTrainConfig;
use crate::trace::{PerturbSteps, TraceNoise};
use crate::vins::VinsConfig;

/// The value serde fills in for every field a config file may leave out, as a tree shaped
/// like the config. The sections that implement `Default` give theirs; the test
/// `a_minimal_config_is_only_its_required_fields` fails when a field with a default is
/// missing here.
fn defaults() -> Value {
    let model = to_value(&ModelTrainConfig::default());
    json!({
        "description": "",
        "demos": {
            "action_noise": 0.0,
            "stop_at_success": false,
            "sample": false,
            "expert": "expert",
            "labels": "executed",
        },
        "policy": to_value(&PolicyConfig::default()),
        "bmil": {
            "traces_per_state": 1,
            "perturb": to_value(&PerturbSteps::default()),
            "trace_noise": to_value(&TraceNoise::default()),
            "rollout_length": { "from_epoch": 0 },
            "model": model.clone(),
        },
        "bmil-fwd": {
            "traces_per_state": 1,
            "rollout_length": { "from_epoch": 0 },
            "model": model,
        },
        "vins": to_value(&VinsConfig::default()),
        "dagger": to_value(&DaggerConfig::default()),
        "dart": to_value(&DartConfig::default()),
        "eval": to_value(&EvalSection::default()),
    })
}

pub(crate) fn to_value<T: serde::Serialize>(v: &T) -> Value {
    // plain data of our own: serialising it cannot fail
    serde_json::to_value(v).unwrap_or(Value::Null)
}

/// `value` without the fields equal to `defaults` (recursively) and without nulls; a table
/// left empty is left out too.
pub(crate) fn prune(value: Value, defaults: Option<&Value>) -> Option<Value> {
    match value {
        Value::Null => None,
        Value::Object(fields) => {
            // sorted, whichever map serde_json was built with
            let mut fields: Vec<(String, Value)> = fields.into_iter().collect();
            fields.sort_by(|a, b| a.0.cmp(&b.0));
            let mut kept = Map::new();
            for (k, v) in fields {
                let d = defaults.and_then(|d| d.get(&k));
                if let Some(v) = prune(v, d) {
                    kept.insert(k, v);
                }
            }
            (!kept.is_empty() || defaults.is_none()).then_some(Value::Object(kept))
        }
        v if defaults == Some(&v) => None,
        v => Some(v),
    }
}

impl ExperimentConfig {
    /// The canonical form: the config's fields that differ from their defaults, keys sorted.
    pub fn canonical(&self) -> Value {
        prune(to_value(self), Some(&defaults())).unwrap_or_else(|| Value::Object(Map::new()))
    }

    /// The config's identity: the hash of [`ExperimentConfig::canonical`] (16 hex digits).
    pub fn identity(&self) -> String {
        funnel_core::hash::short_hash(self.canonical().to_string().as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    const MINIMAL_BMIL: &str = r#"
method = "bmil"
env = "point-umaze"
[demos]
episodes = 20
[bmil]
demo_ratio = 0.8
action_strategy = { kind = "scale", c = 40.0 }
rollout_length = { start = 1, end = 10, to_epoch = 800 }
"#;

    const MINIMAL_FWD: &str = r#"
method = "bmil-fwd"
env = "point-umaze"
[demos]
episodes = 20
[bmil-fwd]
demo_ratio = 0.8
rollout_length = { start = 1, end = 10, to_epoch = 800 }
"#;

    fn parse(text: &str) -> ExperimentConfig {
        ExperimentConfig::parse(text, Path::new("t.toml")).expect("config")
    }

    fn keys(v: &Value) -> Vec<String> {
        let mut out = Vec::new();
        fn walk(v: &Value, at: &str, out: &mut Vec<String>) {
            match v {
                Value::Object(m) => {
                    for (k, v) in m {
                        let path = if at.is_empty() {
                            k.clone()
                        } else {
                            format!("{at}.{k}")
                        };
                        walk(v, &path, out);
                    }
                }
                _ => out.push(at.to_string()),
            }
        }
        walk(v, "", &mut out);
        out
    }

    #[test]
    fn a_minimal_config_is_only_its_required_fields() {
        let bmil = keys(&parse(MINIMAL_BMIL).canonical());
        assert_eq!(
            bmil,
            [
                "bmil.action_strategy.c",
                "bmil.action_strategy.kind",
                "bmil.demo_ratio",
                "bmil.rollout_length.end",
                "bmil.rollout_length.start",
                "bmil.rollout_length.to_epoch",
                "demos.episodes",
                "env",
                "method"
            ]
        );
        let fwd = keys(&parse(MINIMAL_FWD).canonical());
        assert!(fwd.iter().all(|k| !k.contains("model")), "{fwd:?}");
        let bc = "method = \"bc\"\nenv = \"point-umaze\"\n[demos]\nepisodes = 20\n";
        assert_eq!(
            keys(&parse(bc).canonical()),
            ["demos.episodes", "env", "method"]
        );
        let vins = bc.replace("\"bc\"", "\"vins\"");
        assert_eq!(keys(&parse(&vins).canonical()).len(), 3);
    }

    #[test]
    fn defaults_written_out_do_not_change_the_identity_and_other_values_do() {
        let base = parse(MINIMAL_BMIL);
        let explicit = parse(
            &format!(
                "{MINIMAL_BMIL}traces_per_state = 1\nperturb = \"first\"\ntrace_noise = \"std\"\n\
             [bmil.model]\nrepeat = 1\nlogvar_bound = \"soft\"\nclamp_in_training = true\n\
             [policy]\nlr = 3e-4\n[eval]\ntrials_per_group = 100\n"
            )
            .replace("episodes = 20", "episodes = 20\nexpert = \"expert\""),
        );
        assert_eq!(explicit.identity(), base.identity());
        // the resolved text round-trips to the same identity
        assert_eq!(parse(&base.to_toml()).identity(), base.identity());
        for other in [
            MINIMAL_BMIL.replace("0.8", "0.7"),
            format!("{MINIMAL_BMIL}perturb = \"every\"\n"),
            format!("{MINIMAL_BMIL}[bmil.model]\nrepeat = 10\n"),
            format!("{MINIMAL_BMIL}[policy]\nlr = 1e-3\n"),
            MINIMAL_BMIL.replace("episodes = 20", "episodes = 20\nseed = 7"),
            MINIMAL_BMIL.replace("episodes = 20", "episodes = 20\nexpert = \"experts/x\""),
            MINIMAL_BMIL.replace("method = \"bmil\"", "method = \"bmil\"\nvariant = \"ref\""),
        ] {
            assert_ne!(parse(&other).identity(), base.identity(), "{other}");
        }
        assert_eq!(base.identity().len(), 16);
    }

    #[test]
    fn intended_labels_need_noisy_demos() {
        let with = |demos: &str| {
            ExperimentConfig::parse(
                &MINIMAL_BMIL.replace("episodes = 20", &format!("episodes = 20\n{demos}")),
                Path::new("t.toml"),
            )
        };
        let e = funnel_core::error_chain(&with("labels = \"intended\"").expect_err("no noise"));
        assert!(
            e.contains("demos.labels") && e.contains("action_noise"),
            "{e}"
        );
        let ok = with("labels = \"intended\"\naction_noise = 0.1").expect("noisy");
        assert_eq!(ok.demos.labels, crate::DemoLabels::Intended);
        assert_ne!(
            ok.identity(),
            with("action_noise = 0.1").expect("noisy").identity()
        );
        assert_eq!(
            with("labels = \"executed\"").expect("default").identity(),
            parse(MINIMAL_BMIL).identity()
        );
    }

    #[test]
    fn the_gmm_section_is_the_gmm_heads_only() {
        let with = |policy: &str| {
            ExperimentConfig::parse(
                &MINIMAL_BMIL.replace("[bmil]", &format!("[policy]\n{policy}\n[bmil]")),
                Path::new("t.toml"),
            )
        };
        let ok = with("head = \"gmm\"\ngmm = { modes = 3 }").expect("gmm head");
        assert_eq!((ok.policy.gmm.modes, ok.policy.gmm.min_std), (3, 1e-4));
        // the defaults written out change nothing, with any head
        let plain = with("gmm = { modes = 5, min_std = 1e-4 }").expect("defaults");
        assert_eq!(plain.identity(), parse(MINIMAL_BMIL).identity());
        for (policy, field) in [
            ("gmm = { modes = 3 }", "policy.gmm"),
            ("head = \"gmm\"\ngmm = { modes = 0 }", "policy.gmm.modes"),
            (
                "head = \"gmm\"\ngmm = { min_std = 0.0 }",
                "policy.gmm.min_std",
            ),
        ] {
            let e = funnel_core::error_chain(&with(policy).expect_err(policy));
            assert!(e.contains(field), "{policy}: {e}");
        }
    }

    #[test]
    fn a_recurrent_policy_is_bcs_only_and_its_fields_are_checked() {
        let bc = |policy: &str| {
            ExperimentConfig::parse(
                &format!(
                    "method = \"bc\"\nenv = \"point-umaze\"\n[demos]\nepisodes = 2\n[policy]\n{policy}\n"
                ),
                Path::new("t.toml"),
            )
        };
        let ok = bc("hidden = []\nrecurrent = { cell = \"gru\" }").expect("bc-rnn");
        let r = ok.policy.recurrent.expect("recurrent");
        assert_eq!(
            (r.cell, r.layers, r.hidden, r.sequence),
            (crate::RecurrentCell::Gru, 2, 400, 10)
        );
        // an empty MLP only on top of recurrent layers
        for (policy, field) in [
            ("hidden = []", "policy.hidden"),
            ("recurrent = { layers = 0 }", "policy.recurrent.layers"),
            ("recurrent = { sequence = 0 }", "policy.recurrent.sequence"),
        ] {
            let e = funnel_core::error_chain(&bc(policy).expect_err(policy));
            assert!(e.contains(field), "{policy}: {e}");
        }
        let e = ExperimentConfig::parse(
            &MINIMAL_BMIL.replace("[bmil]", "[policy.recurrent]\n[bmil]"),
            Path::new("t.toml"),
        )
        .expect_err("bmil has no recurrent policy");
        assert!(
            funnel_core::error_chain(&e).contains("policy.recurrent"),
            "{e}"
        );
    }

    #[test]
    fn a_variant_names_the_row_and_a_bad_one_is_refused() {
        let v = parse(
            &MINIMAL_BMIL.replace("method = \"bmil\"", "method = \"bmil\"\nvariant = \"ref\""),
        );
        assert_eq!(v.row().as_str(), "bmil-ref");
        assert_eq!(parse(&v.to_toml()).row().as_str(), "bmil-ref");
        assert_eq!(parse(MINIMAL_BMIL).row().as_str(), "bmil");
        for bad in ["fwd", "Ref", "", "a b"] {
            let text = MINIMAL_BMIL.replace(
                "method = \"bmil\"",
                &format!("method = \"bmil\"\nvariant = \"{bad}\""),
            );
            let e = ExperimentConfig::parse(&text, Path::new("t.toml")).expect_err(bad);
            let chain = funnel_core::error_chain(&e);
            assert!(chain.contains("variant"), "{chain}");
        }
    }
}
