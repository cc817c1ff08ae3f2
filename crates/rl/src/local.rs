//! `rl::local`: the single-process reference trainer.
//!
//! It composes the very parts the distributed runtime runs in separate processes — actors, the
//! replay table with its rate limiter, the learners — in one thread and in a fixed order, so a seed
//! gives exactly one result:
//!
//! - **DQN family**: actors take turns; each sends a rollout of `rollout_len` steps per env into
//!   the table, then the learner takes every step the rate limiter allows, then the actors act on
//!   the new params. With one actor and `rollout_len = 1` this is the chapter's loop (append, train,
//!   copy the target at episode end).
//! - **A2C**: every actor collects one rollout at the current params version; one learner step on
//!   their union, in actor order (the barrier).
//! - **A3C**: actors take turns; each takes the latest params, collects a rollout, computes its
//!   gradient, and the learner applies it at once.
//! - **REINFORCE**: every actor collects `episodes_per_update` complete episodes; one update on the
//!   union, in actor order.
//! - **IMPALA**: actors take turns; each takes the latest params and collects a trajectory, which
//!   the learner takes at once; every `impala.batch_trajectories` trajectories it takes one V-trace
//!   step on them, in the order taken.
//!
//! The trainer reports through an [`Observer`] (episode records, periodic learner records) and
//! owns no clock and no file: the caller stamps times and writes logs.

use nn::Adam;

use crate::actor::{PolicyActor, ValueActor};
use crate::collect::{EpisodeCollector, collect_episodes, collect_rollout};
use crate::config::{Algo, Config, Family};
use crate::dqn::DqnLearner;
use crate::init::{initial_params, make_adam};
use crate::pacing::{PolicyLag, TargetCopies};
use crate::pg::{self, PgWorkspace};
use crate::record::{EpisodeRecord, LearnerRecord, PG_LOG_EVERY, VALUE_LOG_EVERY};
use crate::replay::{Prioritization, RateLimiter, ReplayTable, SampledBatch};
use crate::schedule::per_beta;
use crate::seeds::{self, Stream};
use crate::transition::{EpisodeStats, Rollout, Transition};

/// Receives what the trainer reports.
pub trait Observer {
    /// An episode ended.
    fn episode(&mut self, record: &EpisodeRecord);
    /// Periodic learner metrics.
    fn learner(&mut self, record: &LearnerRecord);
    /// Polled between steps with the learner's current params (an observer may evaluate
    /// them): true ends the run early (e.g. Ctrl-C, or an evaluation that reached its goal).
    fn stop_requested(&mut self, current: Current<'_>) -> bool {
        let _ = current;
        false
    }
}

/// The learner's params between two steps, and where the run is.
#[derive(Debug, Clone, Copy)]
pub struct Current<'a> {
    /// The params.
    pub params: &'a [f32],
    /// Their version (learner steps).
    pub params_version: u64,
    /// Env steps of the run.
    pub env_steps: u64,
}

/// The result of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Final params.
    pub params: Vec<f32>,
    /// Episodes run.
    pub episodes: u64,
    /// Env steps taken.
    pub env_steps: u64,
    /// Learner steps taken.
    pub learner_steps: u64,
    /// The run ended because the observer asked.
    pub stopped_early: bool,
}

/// Counts episodes against the budget and forwards records to the observer.
struct EpisodeLog<'a> {
    observer: &'a mut dyn Observer,
    budget: u64,
    episodes: u64,
}

impl EpisodeLog<'_> {
    fn full(&self) -> bool {
        self.episodes >= self.budget
    }

    /// Records `stats` (until the budget is reached); returns how many were recorded.
    fn record(&mut self, stats: &[EpisodeStats], env_steps: u64) -> usize {
        let mut recorded = 0;
        for s in stats {
            if self.full() {
                break;
            }
            self.observer.episode(&EpisodeRecord {
                actor: s.actor_idx,
                episode: self.episodes,
                episode_return: s.episode_return,
                length: s.length,
                env_steps,
                params_version: s.params_version,
            });
            self.episodes += 1;
            recorded += 1;
        }
        recorded
    }
}

/// Runs `config` to its episode budget (or until the observer asks to stop).
pub fn train(config: &Config, observer: &mut dyn Observer) -> Outcome {
    let mut log = EpisodeLog {
        observer,
        budget: config.episodes,
        episodes: 0,
    };
    match config.algo.family() {
        Family::Replay => train_value(config, &mut log),
        Family::Gradients => train_a3c(config, &mut log),
        Family::Barrier if config.algo == Algo::Reinforce => train_reinforce(config, &mut log),
        Family::Barrier => train_a2c(config, &mut log),
        Family::Trajectories => train_impala(config, &mut log),
    }
}

fn train_value(config: &Config, log: &mut EpisodeLog) -> Outcome {
    let d = &config.dqn;
    let params = initial_params(config);
    let mut actors: Vec<ValueActor> = (0..config.actors)
        .map(|i| ValueActor::new(config, i, &params))
        .collect();
    let mut learner = DqnLearner::new(config, params);
    let prioritization = d.prioritized.then_some(Prioritization {
        alpha: d.per_alpha,
        eps: d.per_eps,
    });
    let mut table = ReplayTable::new(d.replay_capacity, prioritization);
    let limiter = RateLimiter {
        min_size: d.min_size as u64,
        samples_per_insert: d.samples_per_insert,
        batch_size: d.batch_size as u64,
    };
    let mut replay_rng = seeds::rng(config.seed, Stream::Replay, 0);
    let mut batch = SampledBatch::default();
    let mut transitions: Vec<Transition> = Vec::new();
    let mut finished: Vec<EpisodeStats> = Vec::new();
    let mut env_steps = 0u64;
    let mut last = LearnerRecord::default();
    let mut target_copies = TargetCopies::new();
    let mut stopped_early = false;

    'run: while !log.full() {
        for actor in &mut actors {
            if actor.params_version() != learner.learner_steps() {
                actor.set_params(learner.params(), learner.learner_steps());
            }
            let steps_before = actor.env_steps();
            for _ in 0..d.rollout_len {
                actor.step(&mut transitions, &mut finished);
            }
            // Not the transitions: n-step ones leave the actor late.
            env_steps += actor.env_steps() - steps_before;
            for t in transitions.drain(..) {
                table.insert(t);
            }
            while learner.learner_steps() < limiter.allowed_learner_steps(table.inserted()) {
                let beta = per_beta(d.per_beta_start, d.per_beta_steps, learner.learner_steps());
                table.sample(d.batch_size, beta, &mut replay_rng, &mut batch);
                let stats = learner.step(&batch);
                table.update_priorities(&batch.keys, learner.td_errors());
                last.loss = stats.loss;
                last.mean_q = Some(stats.mean_q);
                last.grad_norm = Some(stats.grad_norm);
                if learner.learner_steps().is_multiple_of(VALUE_LOG_EVERY) {
                    last.learner_steps = learner.learner_steps();
                    last.env_steps = env_steps;
                    last.episodes = log.episodes;
                    last.epsilon = Some(actor.current_epsilon());
                    log.observer.learner(&last);
                }
            }
            // Copies of the target at the same point are one copy: once however many ended.
            if !finished.is_empty() {
                target_copies
                    .on_round_with_episode_ends(limiter.allowed_learner_steps(table.inserted()));
            }
            for _ in 0..target_copies.due(learner.learner_steps()) {
                learner.on_episode_end();
            }
            log.record(&finished, env_steps);
            finished.clear();
            if log.full() {
                break 'run;
            }
            let current = Current {
                params: learner.params(),
                params_version: learner.learner_steps(),
                env_steps,
            };
            if log.observer.stop_requested(current) {
                stopped_early = true;
                break 'run;
            }
        }
    }
    Outcome {
        params: learner.params().to_vec(),
        episodes: log.episodes,
        env_steps,
        learner_steps: learner.learner_steps(),
        stopped_early,
    }
}

/// What the four policy-gradient trainers share: the learner's params and Adam, the actors,
/// the gradient buffers and the run's counters.
struct PgRun {
    params: Vec<f32>,
    actors: Vec<PolicyActor>,
    adam: Adam,
    pw: PgWorkspace,
    grads: Vec<f32>,
    finished: Vec<EpisodeStats>,
    env_steps: u64,
    version: u64,
    /// The asynchronous trainers' largest policy lag since the last learner record.
    lag_max: u64,
}

impl PgRun {
    fn new(config: &Config) -> Self {
        let params = initial_params(config);
        let actors = (0..config.actors)
            .map(|i| PolicyActor::new(config, i, &params))
            .collect();
        Self {
            grads: vec![0.0; params.len()],
            adam: make_adam(config),
            pw: PgWorkspace::new(config),
            actors,
            params,
            finished: Vec::new(),
            env_steps: 0,
            version: 0,
            lag_max: 0,
        }
    }

    /// After a synchronous update (A2C, REINFORCE): every actor takes the new params, the learner
    /// record and the episodes of the round are reported. Returns true when the observer asks to
    /// stop.
    fn end_synchronous_update(&mut self, log: &mut EpisodeLog, stats: &pg::PgStats) -> bool {
        for actor in &mut self.actors {
            actor.set_params(&self.params, self.version);
        }
        report_pg(log, self.version, self.env_steps, stats, None);
        log.record(&self.finished, self.env_steps);
        self.finished.clear();
        log.observer.stop_requested(self.current())
    }

    fn current(&self) -> Current<'_> {
        Current {
            params: &self.params,
            params_version: self.version,
            env_steps: self.env_steps,
        }
    }

    fn outcome(self, log: &EpisodeLog, stopped_early: bool) -> Outcome {
        Outcome {
            params: self.params,
            episodes: log.episodes,
            env_steps: self.env_steps,
            learner_steps: self.version,
            stopped_early,
        }
    }
}

/// A2C and PPO: a round of every actor's rollout, then the synchronous update on them.
fn train_a2c(config: &Config, log: &mut EpisodeLog) -> Outcome {
    let mut run = PgRun::new(config);
    let mut rng = seeds::rng(config.seed, Stream::Learner, 0);
    let mut stopped_early = false;
    while !log.full() {
        let mut rollouts = Vec::with_capacity(run.actors.len());
        for (i, actor) in run.actors.iter_mut().enumerate() {
            let rollout = collect_rollout(actor, i, config.pg.rollout_len, &mut run.finished);
            run.env_steps += rollout.transitions.len() as u64;
            rollouts.push(rollout);
        }
        let refs: Vec<&Rollout> = rollouts.iter().collect();
        let stats = pg::rollout_update(
            config,
            &mut run.pw,
            (&mut run.params, &mut run.adam),
            &refs,
            &mut rng,
            &mut run.grads,
        );
        run.version += 1;
        if run.end_synchronous_update(log, &stats) {
            stopped_early = true;
            break;
        }
    }
    run.outcome(log, stopped_early)
}

/// The learner record of step `version`, when one is due. `lag` (none in the synchronous
/// families): the step's data's policy lag, and the largest since the last record, which a
/// record takes back to 0.
fn report_pg(
    log: &mut EpisodeLog,
    version: u64,
    env_steps: u64,
    stats: &pg::PgStats,
    lag: Option<(PolicyLag, &mut u64)>,
) {
    let lag = lag.map(|(step, largest)| {
        *largest = (*largest).max(step.max);
        (step.mean, largest)
    });
    if version.is_multiple_of(PG_LOG_EVERY) {
        log.observer.learner(&LearnerRecord {
            learner_steps: version,
            env_steps,
            episodes: log.episodes,
            loss: stats.policy_loss,
            value_loss: stats.value_loss,
            entropy: stats.entropy,
            policy_lag: lag.as_ref().map_or(0.0, |(mean, _)| *mean),
            policy_lag_max: lag.map(|(_, largest)| std::mem::take(largest) as f64),
            ..LearnerRecord::default()
        });
    }
}

fn train_a3c(config: &Config, log: &mut EpisodeLog) -> Outcome {
    let mut run = PgRun::new(config);
    let mut stopped_early = false;
    'run: while !log.full() {
        for (i, actor) in run.actors.iter_mut().enumerate() {
            actor.set_params(&run.params, run.version);
            let rollout = collect_rollout(actor, i, config.pg.rollout_len, &mut run.finished);
            run.env_steps += rollout.transitions.len() as u64;
            // The actor's gradient, computed with the params it acted with.
            let stats = pg::actor_critic_gradient(
                config,
                &mut run.pw,
                actor.params(),
                &[&rollout],
                &mut run.grads,
            );
            let lag = run.version - rollout.params_version;
            let lag = PolicyLag {
                mean: lag as f64,
                max: lag,
            };
            run.adam.step(&mut run.params, &run.grads);
            run.version += 1;
            report_pg(
                log,
                run.version,
                run.env_steps,
                &stats,
                Some((lag, &mut run.lag_max)),
            );
            log.record(&run.finished, run.env_steps);
            run.finished.clear();
            if log.full() {
                break 'run;
            }
            let current = Current {
                params: &run.params,
                params_version: run.version,
                env_steps: run.env_steps,
            };
            if log.observer.stop_requested(current) {
                stopped_early = true;
                break 'run;
            }
        }
    }
    run.outcome(log, stopped_early)
}

fn train_impala(config: &Config, log: &mut EpisodeLog) -> Outcome {
    let impala = config
        .impala
        .expect("a validated IMPALA config has its [impala] settings");
    let mut run = PgRun::new(config);
    let mut batch: Vec<Rollout> = Vec::with_capacity(impala.batch_trajectories);
    let mut stopped_early = false;
    'run: while !log.full() {
        for i in 0..run.actors.len() {
            let actor = &mut run.actors[i];
            actor.set_params(&run.params, run.version);
            let trajectory = collect_rollout(actor, i, config.pg.rollout_len, &mut run.finished);
            run.env_steps += trajectory.transitions.len() as u64;
            batch.push(trajectory);
            if batch.len() == impala.batch_trajectories {
                let lag = PolicyLag::of(&batch, run.version);
                let refs: Vec<&Rollout> = batch.iter().collect();
                let stats = pg::impala_update(
                    config,
                    &impala,
                    &mut run.pw,
                    (&mut run.params, &mut run.adam),
                    &refs,
                    &mut run.grads,
                );
                run.version += 1;
                report_pg(
                    log,
                    run.version,
                    run.env_steps,
                    &stats,
                    Some((lag, &mut run.lag_max)),
                );
                batch.clear();
            }
            // A trajectory's episodes are logged once the learner has taken it.
            log.record(&run.finished, run.env_steps);
            run.finished.clear();
            if log.full() {
                break 'run;
            }
            if log.observer.stop_requested(run.current()) {
                stopped_early = true;
                break 'run;
            }
        }
    }
    run.outcome(log, stopped_early)
}

fn train_reinforce(config: &Config, log: &mut EpisodeLog) -> Outcome {
    let mut run = PgRun::new(config);
    let mut collectors: Vec<EpisodeCollector> = run
        .actors
        .iter()
        .map(|a| EpisodeCollector::new(a.n_envs()))
        .collect();
    let mut rng = seeds::rng(config.seed, Stream::Learner, 0);
    let mut stopped_early = false;
    while !log.full() {
        let mut episodes = Vec::new();
        for (actor, collector) in run.actors.iter_mut().zip(&mut collectors) {
            let before = actor.env_steps();
            episodes.extend(collect_episodes(
                actor,
                collector,
                config.pg.episodes_per_update,
                &mut run.finished,
            ));
            run.env_steps += actor.env_steps() - before;
        }
        let stats = pg::reinforce_update(
            config,
            &mut run.pw,
            &mut run.params,
            &mut run.adam,
            &episodes,
            &mut rng,
            &mut run.grads,
        );
        run.version += 1;
        if run.end_synchronous_update(log, &stats) {
            stopped_early = true;
            break;
        }
    }
    run.outcome(log, stopped_early)
}
