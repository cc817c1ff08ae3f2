//! Resolving a run's configuration: preset, then config file, then flags.
//!
//! The preset is chosen by `env`, `algo`, `preset` and `hidden` (flags first, then the file,
//! then the defaults: CartPole, the fast preset's A2C — SAC on an env whose actions are
//! continuous — at hidden 32). The file's values replace the preset's field by field (a
//! nested table replaces only the keys it names), flags replace both, and the result is
//! validated once. Unknown keys, wrong types and out-of-range values are errors that name the
//! field.

use std::fs;
use std::path::Path;

use anyhow::{Context, bail};
use envs::EnvKind;
use rl::presets::preset_for;
use rl::{Algo, Config, Preset, ValidConfig};

/// Values given on the command line; `None` leaves the file's or preset's value.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    /// `--env`.
    pub env: Option<EnvKind>,
    /// `--algo`.
    pub algo: Option<Algo>,
    /// `--preset`.
    pub preset: Option<Preset>,
    /// `--hidden`.
    pub hidden: Option<usize>,
    /// `--seed`.
    pub seed: Option<u64>,
    /// `--episodes`.
    pub episodes: Option<u64>,
    /// `--actors`.
    pub actors: Option<usize>,
    /// `--envs-per-actor`.
    pub envs_per_actor: Option<usize>,
    /// Actors when neither the flag nor the file sets them (the preset's count otherwise):
    /// `fulcrum train` runs 2 actors by default.
    pub default_actors: Option<usize>,
}

/// The algorithm of a run whose flags and config file name none: the main job's. A2C, because
/// it gives a verified agent (greedy 500 over 100 fresh episodes) on every seed measured, in
/// under a second; the tuned DDQN does on 7 of 10 (docs/results.md).
pub const MAIN_JOB_ALGO: Algo = Algo::A2c;

/// The algorithm of a run on `env` whose flags and config file name none: the main job's on a
/// discrete env; PPO on one whose actions are continuous — its Gaussian policy trains on the
/// distributed default (SAC and TD3 only locally) and swings Pendulum-v1 up within RL Zoo's
/// budget on 10 of 10 seeds no choice saw, where A2C, the main job's, reached 4 of 10 in ten
/// times the env steps (docs/results.md, *Gaussian PPO and A2C on Pendulum-v1*).
pub fn default_algo(env: EnvKind) -> Algo {
    match env.action_space() {
        envs::ActionSpace::Discrete(_) => MAIN_JOB_ALGO,
        envs::ActionSpace::Box(_) => Algo::Ppo,
    }
}

/// Actors of a `fulcrum train` run when neither `--actors` nor the config file sets them.
pub const TRAIN_DEFAULT_ACTORS: usize = 2;

/// `over`'s keys replace `base`'s, a nested table key by key.
pub fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

fn pick<T: serde::de::DeserializeOwned>(
    table: &toml::Table,
    key: &str,
) -> anyhow::Result<Option<T>> {
    table
        .get(key)
        .map(|v| {
            v.clone()
                .try_into()
                .with_context(|| format!("config field `{key}`"))
        })
        .transpose()
}

/// Parses a complete configuration (as written to a run directory's `config.toml`).
pub fn parse_complete(text: &str) -> anyhow::Result<ValidConfig> {
    let table: toml::Table = toml::from_str(text).context("not valid TOML")?;
    Ok(ValidConfig::new(from_table(table)?)?)
}

fn from_table(table: toml::Table) -> anyhow::Result<Config> {
    let value = toml::Value::Table(table);
    serde_path_to_error::deserialize(value).map_err(|err| {
        let path = err.path().to_string();
        anyhow::anyhow!("config field `{path}`: {}", err.into_inner())
    })
}

/// The resolved configuration for a run.
pub fn resolve(file: Option<&Path>, overrides: &Overrides) -> anyhow::Result<ValidConfig> {
    match file {
        Some(path) => {
            let text = fs::read_to_string(path)
                .with_context(|| format!("cannot read config file {}", path.display()))?;
            resolve_text(&text, overrides)
                .with_context(|| format!("in config file {}", path.display()))
        }
        None => resolve_table(toml::Table::new(), overrides),
    }
}

/// The resolved configuration for a run whose config file holds `text`.
pub fn resolve_text(text: &str, overrides: &Overrides) -> anyhow::Result<ValidConfig> {
    let file_table: toml::Table = toml::from_str(text).context("not valid TOML")?;
    resolve_table(file_table, overrides)
}

/// The resolved configuration for a run whose config file's keys are `file_table` (as a sweep's
/// point gives them).
pub fn resolve_table(
    file_table: toml::Table,
    overrides: &Overrides,
) -> anyhow::Result<ValidConfig> {
    let env = match overrides.env {
        Some(e) => e,
        None => pick(&file_table, "env")?.unwrap_or_default(),
    };
    let algo = match overrides.algo {
        Some(a) => a,
        None => pick(&file_table, "algo")?.unwrap_or_else(|| default_algo(env)),
    };
    let chosen_preset = match overrides.preset {
        Some(p) => p,
        None => pick(&file_table, "preset")?.unwrap_or(Preset::Fast),
    };
    let hidden = match overrides.hidden {
        Some(h) => h,
        None => pick(&file_table, "hidden")?.unwrap_or(32),
    };
    if hidden == 0 {
        bail!("config field `hidden`: must be at least 1");
    }
    let base = preset_for(env, algo, chosen_preset, hidden);
    let mut table = match toml::Value::try_from(&base).context("serialising the preset")? {
        toml::Value::Table(t) => t,
        _ => bail!("a preset serialises to a table"),
    };
    let file_sets_actors = file_table.contains_key("actors");
    merge(&mut table, file_table);
    let mut config = from_table(table)?;
    // The file may not contradict the choice made by flags.
    config.env = env;
    config.algo = algo;
    config.preset = chosen_preset;
    config.hidden = hidden;
    if let Some(seed) = overrides.seed {
        config.seed = seed;
    }
    if let Some(episodes) = overrides.episodes {
        config.episodes = episodes;
    }
    if let Some(actors) = overrides
        .actors
        .or(overrides.default_actors.filter(|_| !file_sets_actors))
    {
        config.actors = actors;
    }
    if let Some(envs) = overrides.envs_per_actor {
        config.envs_per_actor = envs;
    }
    Ok(ValidConfig::new(config)?)
}

/// The TOML text of a resolved configuration.
pub fn to_toml(config: &Config) -> anyhow::Result<String> {
    toml::to_string(config).context("serialising the config")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, text: &str) -> std::path::PathBuf {
        let path = dir.join("run.toml");
        fs::write(&path, text).expect("write");
        path
    }

    #[test]
    fn file_overrides_preset_field_by_field_and_flags_win() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = write(
            dir.path(),
            "algo = \"dqn\"\nseed = 7\n[dqn]\nbatch_size = 32\n[optim]\nlr = 0.01\n",
        );
        let config = resolve(
            Some(&path),
            &Overrides {
                seed: Some(9),
                ..Overrides::default()
            },
        )
        .expect("valid");
        assert_eq!(config.algo, Algo::Dqn);
        assert_eq!(config.seed, 9);
        assert_eq!(config.dqn.batch_size, 32);
        assert_eq!(config.optim.lr, 0.01);
        let untouched = rl::presets::preset(Algo::Dqn, Preset::Tuned, 32);
        assert_eq!(config.dqn.replay_capacity, untouched.dqn.replay_capacity);
    }

    #[test]
    fn a_continuous_env_without_an_algorithm_gets_ppo() {
        for (env, algo) in [
            (EnvKind::CartPole, MAIN_JOB_ALGO),
            (EnvKind::Acrobot, MAIN_JOB_ALGO),
            (EnvKind::Pendulum, Algo::Ppo),
            (EnvKind::MountainCarContinuous, Algo::Ppo),
        ] {
            let overrides = Overrides {
                env: Some(env),
                ..Overrides::default()
            };
            let config = resolve(None, &overrides).expect("resolves");
            assert_eq!(config.algo, algo, "{env}");
        }
    }

    #[test]
    fn resolved_config_round_trips_through_toml() {
        for env in EnvKind::ALL {
            for algo in Algo::every().filter(|a| a.acts_in(&env.action_space())) {
                let config = resolve(
                    None,
                    &Overrides {
                        env: Some(env),
                        algo: Some(algo),
                        ..Overrides::default()
                    },
                )
                .expect("valid");
                assert_eq!(config.env, env);
                assert_eq!(config.net_spec().n_inputs, env.obs_dim());
                let text = to_toml(&config).expect("toml");
                assert_eq!(parse_complete(&text).expect("parses"), config, "{text}");
            }
        }
    }

    #[test]
    fn an_observation_map_is_a_network_key_and_reaches_the_network() {
        let text = "env = \"mountaincar\"\n[network]\nobs_norm = \"bounds\"\n";
        let config = resolve_text(text, &Overrides::default()).expect("valid");
        let norm = config.net_spec().input_norm.expect("an input map");
        assert_eq!(norm.center.len(), 2);
        assert!((norm.scale[1] - 1.0 / 0.07).abs() < 1e-3, "{norm:?}");
        let written = to_toml(&config).expect("toml");
        assert!(written.contains("obs_norm = \"bounds\""), "{written}");
        assert_eq!(parse_complete(&written).expect("parses"), config);
        // Without it nothing is written, so every earlier config (and its hash) stays as it was.
        let plain = resolve_text("env = \"mountaincar\"\n", &Overrides::default()).expect("valid");
        assert!(!to_toml(&plain).expect("toml").contains("obs_norm"));
        assert_eq!(plain.net_spec().input_norm, None);
    }

    #[test]
    fn the_env_comes_from_the_flag_then_the_file() {
        let from_file = resolve_text("env = \"mountaincar\"\n", &Overrides::default());
        assert_eq!(from_file.expect("valid").env, EnvKind::MountainCar);
        let flag = Overrides {
            env: Some(EnvKind::Acrobot),
            ..Overrides::default()
        };
        let config = resolve_text("env = \"mountaincar\"\n", &flag).expect("valid");
        assert_eq!(config.env, EnvKind::Acrobot);
        assert_eq!(config.failure_reward, None, "Acrobot's preset has none");
        let default = resolve_text("", &Overrides::default()).expect("valid");
        assert_eq!(default.env, EnvKind::CartPole);
    }

    #[test]
    fn bad_files_get_errors_naming_the_field() {
        let dir = tempfile::tempdir().expect("tempdir");
        let cases = [
            ("[optim]\nlr2 = 0.1\n", "lr2"),
            ("[optim]\nlr = \"fast\"\n", "optim.lr"),
            ("[optim]\nlr = -0.001\n", "optim.lr"),
            (
                "algo = \"ddqn\"\n[dqn]\nbatch_size = 300000\n",
                "dqn.batch_size",
            ),
            ("[eval]\nepisodes = 0\n", "eval.episodes"),
            ("[eval]\nfinal_episodes = 100001\n", "eval.final_episodes"),
            ("[eval]\nevery = 5\n", "every"),
            ("[network]\nobs_norm = \"zscore\"\n", "obs_norm"),
            ("algo = \"sarsa\"\n", "algo"),
            (
                "env = \"lunarlander\"\n",
                "the envs are cartpole, acrobot, mountaincar, pendulum, mountaincar-continuous",
            ),
            (
                "env = \"pendulum\"\nalgo = \"sac\"\n[sac]\nreplay_capacity = 1000000000\n",
                "config field `sac.replay_capacity`: 1000000000 is more than 100000000",
            ),
            (
                "env = \"pendulum\"\nalgo = \"sac\"\n[optim]\nvalue_lr = 0.001\n",
                "config field `optim.value_lr`: is not SAC's, and this run trains SAC",
            ),
            (
                "algo = \"dqn\"\n[dqn]\nreplay_capacity = 5000000000\n",
                "config field `dqn.replay_capacity`",
            ),
            (
                "env = \"pendulum\"\nalgo = \"a3c\"\n",
                "config field `env`: Pendulum-v1's actions are continuous (Box(-2.0, 2.0, (1,))), and A3C acts in a discrete space",
            ),
            (
                "env = \"acrobot\"\nfailure_reward = -100.0\n",
                "failure_reward",
            ),
            ("hidden = 0\n", "hidden"),
            ("gamma = 1.5\n", "gamma"),
            (
                "[optim.lr_decay]\nfinal_fraction = 0.0\nlearner_steps = 10\n",
                "optim.lr_decay",
            ),
            (
                "algo = \"dqn\"\n[optim.lr_decay]\nfinal_fraction = 0.5\n",
                "learner_steps",
            ),
            ("this is not toml", "TOML"),
            ("algo = \"ppo\"\n[ppo]\nclip = 1.5\n", "ppo.clip"),
            ("algo = \"ppo\"\n[ppo]\nclip = 0.0\n", "ppo.clip"),
            ("algo = \"ppo\"\n[ppo]\nepochs = 0\n", "ppo.epochs"),
            (
                "algo = \"ppo\"\n[ppo]\nbatch_size = 65\n",
                "`ppo.batch_size`: 65 is more than a round's 64 transitions",
            ),
            (
                "algo = \"ppo\"\n[ppo]\nvalue_clip = -1.0\n",
                "ppo.value_clip",
            ),
            ("algo = \"ppo\"\n[ppo]\ntarget_kl = 0.0\n", "ppo.target_kl"),
            ("algo = \"ppo\"\n[pg]\ngae_lambda = 1.5\n", "pg.gae_lambda"),
            (
                "algo = \"ppo\"\npreset = \"paper\"\n[ppo]\nanneal_clip = true\n",
                "ppo.anneal_clip",
            ),
            ("algo = \"ppo\"\n[pg]\nrollout_len = 0\n", "pg.rollout_len"),
            (
                "algo = \"a2c\"\n[ppo]\nclip = 0.1\nepochs = 4\nbatch_size = 8\nanneal_clip = false\n",
                "is PPO's, and this run trains A2C",
            ),
            (
                "algo = \"impala\"\n[impala]\nrho_bar = 0.5\nc_bar = 1.0\n",
                "`impala.rho_bar`: 0.5 is below impala.c_bar 1",
            ),
            (
                "algo = \"impala\"\n[impala]\nc_bar = -1.0\n",
                "impala.c_bar",
            ),
            (
                "algo = \"impala\"\n[impala]\nrho_bar = inf\n",
                "impala.rho_bar",
            ),
            (
                "algo = \"impala\"\n[impala]\nbatch_trajectories = 0\n",
                "impala.batch_trajectories",
            ),
            ("algo = \"impala\"\n[impala]\nrho = 1.0\n", "rho"),
            (
                "algo = \"impala\"\n[pg]\ngae_lambda = -0.1\n",
                "pg.gae_lambda",
            ),
            (
                "algo = \"impala\"\n[pg]\nrollout_len = 0\n",
                "pg.rollout_len",
            ),
            (
                "algo = \"a3c\"\n[impala]\nrho_bar = 1.0\nc_bar = 1.0\nbatch_trajectories = 2\n",
                "is IMPALA's, and this run trains A3C",
            ),
        ];
        for (text, needle) in cases {
            let path = write(dir.path(), text);
            let err = resolve(Some(&path), &Overrides::default()).expect_err(text);
            let message = format!("{err:#}");
            assert!(message.contains(needle), "{text:?}: {message}");
        }
        let err = resolve(
            Some(&dir.path().join("missing.toml")),
            &Overrides::default(),
        )
        .expect_err("missing");
        assert!(format!("{err:#}").contains("cannot read config file"));
    }
}
