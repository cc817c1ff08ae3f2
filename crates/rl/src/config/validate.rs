//! A [`Config`]'s validation: every field checked once, the first problem found returned as a
//! [`ConfigError`] naming the field ([`crate::ValidConfig::new`] runs it).

use super::{
    Algo, Config, Decay, ImpalaConfig, ObsNorm, OffPolicyReplay, PpoConfig, Preset, QLossConfig,
    SacConfig, TargetUpdate, Td3Config,
};

/// A value out of range in a [`Config`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("config field `{field}`: {problem}")]
pub struct ConfigError {
    /// Dotted path of the field.
    pub field: &'static str,
    /// What is wrong with it.
    pub problem: String,
}

fn err(field: &'static str, problem: impl Into<String>) -> ConfigError {
    ConfigError {
        field,
        problem: problem.into(),
    }
}

fn positive_f32(field: &'static str, v: f32) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(err(field, format!("must be finite and positive, got {v}")))
    }
}

fn non_negative_f32(field: &'static str, v: f32) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(err(
            field,
            format!("must be finite and not negative, got {v}"),
        ))
    }
}

/// The most transitions a replay table may hold: 10⁸ (about 10 GB of transitions; a table's
/// slots are 32-bit).
pub const MAX_REPLAY_CAPACITY: usize = 100_000_000;

fn validate_sac(sac: &SacConfig) -> Result<(), ConfigError> {
    if !(sac.tau.is_finite() && sac.tau > 0.0 && sac.tau <= 1.0) {
        return Err(err(
            "sac.tau",
            format!("must be in (0, 1], got {}", sac.tau),
        ));
    }
    positive_f32("sac.init_alpha", sac.init_alpha)?;
    if let Some(h) = sac.target_entropy
        && !h.is_finite()
    {
        return Err(err("sac.target_entropy", "must be finite"));
    }
    Ok(())
}

fn validate_td3(td3: &Td3Config) -> Result<(), ConfigError> {
    if !(td3.tau.is_finite() && td3.tau > 0.0 && td3.tau <= 1.0) {
        return Err(err(
            "td3.tau",
            format!("must be in (0, 1], got {}", td3.tau),
        ));
    }
    at_least_one("td3.policy_delay", td3.policy_delay)?;
    non_negative_f32("td3.target_noise", td3.target_noise)?;
    non_negative_f32("td3.target_noise_clip", td3.target_noise_clip)?;
    non_negative_f32("td3.exploration_noise", td3.exploration_noise)?;
    Ok(())
}

/// The replay settings SAC and TD3 share, named in their own section.
fn validate_off_policy_replay(r: &OffPolicyReplay) -> Result<(), ConfigError> {
    // `ConfigError` names a field with a static string: each section's four.
    let [capacity, batch, starts, updates] = match r.section {
        "td3" => [
            "td3.replay_capacity",
            "td3.batch_size",
            "td3.learning_starts",
            "td3.updates_per_step",
        ],
        _ => [
            "sac.replay_capacity",
            "sac.batch_size",
            "sac.learning_starts",
            "sac.updates_per_step",
        ],
    };
    at_least_one(capacity, r.capacity)?;
    if r.capacity > MAX_REPLAY_CAPACITY {
        return Err(err(
            capacity,
            format!("{} is more than {MAX_REPLAY_CAPACITY}", r.capacity),
        ));
    }
    at_least_one(batch, r.batch_size)?;
    if r.batch_size > r.capacity {
        return Err(err(
            batch,
            format!("{} is larger than {capacity} {}", r.batch_size, r.capacity),
        ));
    }
    if r.batch_size > 65_536 {
        return Err(err(batch, format!("{} is more than 65536", r.batch_size)));
    }
    at_least_one(starts, r.learning_starts)?;
    if !(r.updates_per_step.is_finite() && r.updates_per_step > 0.0 && r.updates_per_step <= 64.0) {
        return Err(err(updates, "must be in (0, 64]"));
    }
    Ok(())
}

fn validate_impala(impala: &ImpalaConfig) -> Result<(), ConfigError> {
    positive_f32("impala.rho_bar", impala.rho_bar)?;
    positive_f32("impala.c_bar", impala.c_bar)?;
    if impala.rho_bar < impala.c_bar {
        return Err(err(
            "impala.rho_bar",
            format!(
                "{} is below impala.c_bar {}: V-trace needs ρ̄ ≥ c̄ (its targets converge to a policy's value only then)",
                impala.rho_bar, impala.c_bar
            ),
        ));
    }
    at_least_one("impala.batch_trajectories", impala.batch_trajectories)?;
    if impala.batch_trajectories > 1024 {
        return Err(err(
            "impala.batch_trajectories",
            format!("{} is more than 1024", impala.batch_trajectories),
        ));
    }
    Ok(())
}

fn at_least_one(field: &'static str, v: usize) -> Result<(), ConfigError> {
    if v >= 1 {
        Ok(())
    } else {
        Err(err(field, "must be at least 1"))
    }
}

impl Config {
    /// Checks every field; the first problem found is returned.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let space = self.env.action_space();
        if !self.algo.acts_in(&space) {
            let (kind, acts, others) = match space {
                envs::ActionSpace::Box(_) => (
                    "continuous",
                    "in a discrete space",
                    Algo::every()
                        .filter(|a| a.acts_in(&space))
                        .map(Algo::name)
                        .collect::<Vec<_>>()
                        .join(", "),
                ),
                envs::ActionSpace::Discrete(_) => {
                    let discrete: Vec<&str> = Algo::ALL.iter().map(|a| a.name()).collect();
                    ("discrete", "in a box", discrete.join(", "))
                }
            };
            return Err(err(
                "env",
                format!(
                    "{}'s actions are {kind} ({}), and {} acts {acts}: train it with {others}",
                    self.env.gym_id(),
                    space.describe(),
                    self.algo.paper_name()
                ),
            ));
        }
        at_least_one("hidden", self.hidden)?;
        if self.hidden > 4096 {
            return Err(err("hidden", format!("{} is more than 4096", self.hidden)));
        }
        if self.episodes == 0 {
            return Err(err("episodes", "must be at least 1"));
        }
        at_least_one("actors", self.actors)?;
        if self.actors > 256 {
            return Err(err("actors", format!("{} is more than 256", self.actors)));
        }
        at_least_one("envs_per_actor", self.envs_per_actor)?;
        if self.envs_per_actor > 4096 {
            return Err(err("envs_per_actor", "is more than 4096"));
        }
        if !(self.gamma.is_finite() && self.gamma > 0.0 && self.gamma <= 1.0) {
            return Err(err(
                "gamma",
                format!("must be in (0, 1], got {}", self.gamma),
            ));
        }
        if let Some(r) = self.failure_reward {
            if !r.is_finite() {
                return Err(err("failure_reward", "must be finite"));
            }
            if self.env.terminates_at_goal() {
                return Err(err(
                    "failure_reward",
                    format!(
                        "replaces the reward of a terminating step, and {} terminates by reaching its goal: leave it out",
                        self.env.gym_id()
                    ),
                ));
            }
        }
        if self.network.obs_norm == ObsNorm::Bounds && self.net_spec().input_norm.is_none() {
            return Err(err(
                "network.obs_norm",
                format!(
                    "\"bounds\" needs an observation component the env bounds, and {} bounds none",
                    self.env.gym_id()
                ),
            ));
        }
        if !(1..=1000).contains(&self.eval.episodes) {
            return Err(err(
                "eval.episodes",
                format!("must be in [1, 1000], got {}", self.eval.episodes),
            ));
        }
        if self.eval.final_episodes > 100_000 {
            return Err(err(
                "eval.final_episodes",
                format!("{} is more than 100000", self.eval.final_episodes),
            ));
        }
        self.adam().validate().map_err(|e| {
            let field = match e.field() {
                "lr" => "optim.lr",
                "beta1" => "optim.beta1",
                "beta2" => "optim.beta2",
                "eps" => "optim.eps",
                "lr_decay" => "optim.lr_decay",
                _ => "optim.max_grad_norm",
            };
            err(field, e.to_string())
        })?;
        if let Some(lr) = self.optim.value_lr {
            positive_f32("optim.value_lr", lr)?;
        }
        if self.network.trunk_layers + self.network.head_layers == 0 {
            return Err(err("network", "needs at least one hidden layer"));
        }
        if Algo::CONTINUOUS.contains(&self.algo) {
            let name = self.algo.paper_name();
            if self.preset == Preset::Paper {
                return Err(err(
                    "preset",
                    format!("the chapter has no {name}: its presets are tuned and fast"),
                ));
            }
            // SAC and TD3 read none of the other algorithms' sections or the value head's rate.
            for (set, field) in [
                (self.ppo.is_some(), "ppo"),
                (self.impala.is_some(), "impala"),
                (self.optim.value_lr.is_some(), "optim.value_lr"),
            ] {
                if set {
                    return Err(err(
                        field,
                        format!("is not {name}'s, and this run trains {name}"),
                    ));
                }
            }
        }
        match (self.algo, &self.td3) {
            (Algo::Td3, Some(td3)) => {
                if self.sac.is_some() {
                    return Err(err("sac", "is SAC's, and this run trains TD3"));
                }
                validate_td3(td3)?;
                return self
                    .off_policy_replay()
                    .map_or(Ok(()), |r| validate_off_policy_replay(&r));
            }
            (Algo::Td3, None) => return Err(err("td3", "a TD3 run needs its [td3] settings")),
            (algo, Some(_)) => {
                return Err(err(
                    "td3",
                    format!("is TD3's, and this run trains {}", algo.paper_name()),
                ));
            }
            (_, None) => {}
        }
        match (self.algo, &self.sac) {
            (Algo::Sac, Some(sac)) => {
                validate_sac(sac)?;
                return self
                    .off_policy_replay()
                    .map_or(Ok(()), |r| validate_off_policy_replay(&r));
            }
            (Algo::Sac, None) => return Err(err("sac", "a SAC run needs its [sac] settings")),
            (algo, Some(_)) => {
                return Err(err(
                    "sac",
                    format!("is SAC's, and this run trains {}", algo.paper_name()),
                ));
            }
            (_, None) => {}
        }
        if self.algo.is_value_based() {
            self.validate_dqn()
        } else {
            self.validate_pg()
        }
    }

    fn validate_dqn(&self) -> Result<(), ConfigError> {
        let d = &self.dqn;
        at_least_one("dqn.replay_capacity", d.replay_capacity)?;
        if d.replay_capacity > MAX_REPLAY_CAPACITY {
            return Err(err(
                "dqn.replay_capacity",
                format!("{} is more than {MAX_REPLAY_CAPACITY}", d.replay_capacity),
            ));
        }
        at_least_one("dqn.batch_size", d.batch_size)?;
        if d.batch_size > d.replay_capacity {
            return Err(err(
                "dqn.batch_size",
                format!(
                    "{} is larger than dqn.replay_capacity {}",
                    d.batch_size, d.replay_capacity
                ),
            ));
        }
        at_least_one("dqn.min_size", d.min_size)?;
        if d.min_size > d.replay_capacity {
            return Err(err(
                "dqn.min_size",
                format!(
                    "{} is larger than dqn.replay_capacity {}",
                    d.min_size, d.replay_capacity
                ),
            ));
        }
        if !(d.samples_per_insert.is_finite() && d.samples_per_insert > 0.0) {
            return Err(err("dqn.samples_per_insert", "must be finite and positive"));
        }
        at_least_one("dqn.rollout_len", d.rollout_len)?;
        at_least_one("dqn.n_step", d.n_step)?;
        if d.n_step > 64 {
            return Err(err("dqn.n_step", format!("{} is more than 64", d.n_step)));
        }
        if d.prioritized {
            if !(d.per_alpha.is_finite() && d.per_alpha >= 0.0) {
                return Err(err("dqn.per_alpha", "must be finite and not negative"));
            }
            if !(d.per_eps.is_finite() && d.per_eps > 0.0) {
                return Err(err("dqn.per_eps", "must be finite and positive"));
            }
            if !(0.0..=1.0).contains(&d.per_beta_start) {
                return Err(err("dqn.per_beta_start", "must be in [0, 1]"));
            }
        }
        if let QLossConfig::Huber { delta } = d.loss {
            positive_f32("dqn.loss.delta", delta)?;
        }
        match d.target_update {
            TargetUpdate::EpisodeEnd => {}
            TargetUpdate::Period { learner_steps } => {
                if learner_steps == 0 {
                    return Err(err("dqn.target_update.learner_steps", "must be at least 1"));
                }
            }
            TargetUpdate::Soft { tau } => {
                if !(tau.is_finite() && tau > 0.0 && tau <= 1.0) {
                    return Err(err(
                        "dqn.target_update.tau",
                        format!("must be in (0, 1], got {tau}"),
                    ));
                }
            }
        }
        let e = &d.epsilon;
        for (field, v) in [("dqn.epsilon.start", e.start), ("dqn.epsilon.end", e.end)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(err(field, format!("must be in [0, 1], got {v}")));
            }
        }
        match e.decay {
            Decay::Exponential { factor } => {
                if !(factor > 0.0 && factor <= 1.0) {
                    return Err(err("dqn.epsilon.decay.factor", "must be in (0, 1]"));
                }
            }
            Decay::Linear { ticks } => {
                if ticks == 0 {
                    return Err(err("dqn.epsilon.decay.ticks", "must be at least 1"));
                }
            }
        }
        Ok(())
    }

    fn validate_pg(&self) -> Result<(), ConfigError> {
        let p = &self.pg;
        non_negative_f32("pg.entropy_coef", p.entropy_coef)?;
        non_negative_f32("pg.value_coef", p.value_coef)?;
        if !(p.gae_lambda.is_finite() && (0.0..=1.0).contains(&p.gae_lambda)) {
            return Err(err("pg.gae_lambda", "must be in [0, 1]"));
        }
        if self.algo == Algo::Reinforce {
            at_least_one("pg.episodes_per_update", p.episodes_per_update)?;
        }
        if matches!(self.algo, Algo::A2c | Algo::Ppo | Algo::Impala) && p.rollout_len == 0 {
            return Err(err(
                "pg.rollout_len",
                format!(
                    "{} needs rollouts of a fixed length (at least 1)",
                    self.algo.paper_name()
                ),
            ));
        }
        match (self.algo, &self.ppo) {
            (Algo::Ppo, Some(ppo)) => self.validate_ppo(ppo),
            (Algo::Ppo, None) => Err(err("ppo", "a PPO run needs its [ppo] settings")),
            (algo, Some(_)) => Err(err(
                "ppo",
                format!("is PPO's, and this run trains {}", algo.paper_name()),
            )),
            (_, None) => Ok(()),
        }?;
        match (self.algo, &self.impala) {
            (Algo::Impala, Some(impala)) => validate_impala(impala),
            (Algo::Impala, None) => Err(err("impala", "an IMPALA run needs its [impala] settings")),
            (algo, Some(_)) => Err(err(
                "impala",
                format!("is IMPALA's, and this run trains {}", algo.paper_name()),
            )),
            (_, None) => Ok(()),
        }
    }

    fn validate_ppo(&self, ppo: &PpoConfig) -> Result<(), ConfigError> {
        if !(ppo.clip.is_finite() && ppo.clip > 0.0 && ppo.clip < 1.0) {
            return Err(err(
                "ppo.clip",
                format!("must be in (0, 1), got {}", ppo.clip),
            ));
        }
        at_least_one("ppo.epochs", ppo.epochs)?;
        if ppo.epochs > 1000 {
            return Err(err(
                "ppo.epochs",
                format!("{} is more than 1000", ppo.epochs),
            ));
        }
        at_least_one("ppo.batch_size", ppo.batch_size)?;
        let round = self.actors * self.envs_per_actor * self.pg.rollout_len;
        if ppo.batch_size > round {
            return Err(err(
                "ppo.batch_size",
                format!(
                    "{} is more than a round's {round} transitions (actors × envs_per_actor × pg.rollout_len)",
                    ppo.batch_size
                ),
            ));
        }
        if let Some(v) = ppo.value_clip {
            positive_f32("ppo.value_clip", v)?;
        }
        if let Some(kl) = ppo.target_kl {
            positive_f32("ppo.target_kl", kl)?;
        }
        if ppo.anneal_clip && self.optim.lr_decay.is_none() {
            return Err(err(
                "ppo.anneal_clip",
                "makes ε fall with optim.lr_decay, which this run does not have",
            ));
        }
        Ok(())
    }
}
