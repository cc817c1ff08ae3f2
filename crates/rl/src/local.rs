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
//! One loop ([`drive`]) runs every family: a round is a turn of each actor — the barrier's is one
//! turn of all of them — and after each turn the episodes that ended in it are reported and the
//! observer may stop the run. A family is a [`Trainer`]: what a turn does.
//!
//! The trainer reports through an [`Observer`] (episode records, periodic learner records) and
//! owns no clock and no file: the caller stamps times and writes logs.

use nn::Adam;

use crate::actor::{Life, PgActor, PolicyActor, ValueActor};
use crate::collect::{EpisodeCollector, collect_episodes, collect_rollout};
use crate::config::{Algo, Family, ImpalaConfig};
use crate::continuous::ContinuousActor;
use crate::dqn::DqnLearner;
use crate::init::{initial_params, make_adam};
use crate::off_policy::OffPolicyLearner;
use crate::pacing::{PolicyLag, TargetCopies};
use crate::pg::{self, PgWorkspace};
use crate::record::{EpisodeRecord, LearnerRecord, PG_LOG_EVERY, VALUE_LOG_EVERY};
use crate::replay::{RateLimiter, ReplayTable, SampledBatch};
use crate::schedule::per_beta;
use crate::seeds::{self, Stream};
use crate::transition::{EpisodeStats, Rollout, Transition};
use crate::valid_config::ValidConfig;
use envs::Continuous;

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
pub fn train(config: &ValidConfig, observer: &mut dyn Observer) -> Outcome {
    let mut log = EpisodeLog {
        observer,
        budget: config.episodes,
        episodes: 0,
    };
    match config.algo.family() {
        Family::Replay if Algo::CONTINUOUS.contains(&config.algo) => {
            drive(ContinuousTrainer::new(config), &mut log)
        }
        Family::Replay => drive(ValueTrainer::new(config), &mut log),
        Family::Gradients => drive(A3cTrainer::new(config), &mut log),
        // A2C's and PPO's Gaussian policy on a box env.
        Family::Barrier if matches!(config.env.action_space(), envs::ActionSpace::Box(_)) => {
            drive(BarrierTrainer::<ContinuousActor>::new(config), &mut log)
        }
        Family::Barrier => drive(BarrierTrainer::<PolicyActor>::new(config), &mut log),
        Family::Trajectories => drive(ImpalaTrainer::new(config), &mut log),
    }
}

/// A family's trainer, as [`drive`] runs it.
trait Trainer {
    /// The observer is handed the params after the turn that filled the budget too (the
    /// barrier's last update, which the distributed learner publishes).
    const OBSERVES_LAST: bool;

    /// Turns in a round.
    fn turns(&self) -> usize;

    /// Turn `i`: actor `i` acts on the latest params and the learner takes what it sent at once
    /// (the barrier: every actor collects, then one update on their union), reporting learner
    /// records to `log`'s observer. The episodes that ended are left in [`Trainer::finished`].
    fn turn(&mut self, i: usize, log: &mut EpisodeLog);

    /// The episodes that ended in the last turn, to be reported (and cleared) by the driver.
    fn finished(&mut self) -> &mut Vec<EpisodeStats>;

    /// The learner's params and where the run is.
    fn current(&self) -> Current<'_>;

    /// The run's end.
    fn outcome(self, episodes: u64, stopped_early: bool) -> Outcome;
}

/// Runs `trainer` until its budget is logged or the observer asks to stop.
fn drive<T: Trainer>(mut trainer: T, log: &mut EpisodeLog) -> Outcome {
    let mut stopped_early = false;
    'run: while !log.full() {
        for i in 0..trainer.turns() {
            trainer.turn(i, log);
            let env_steps = trainer.current().env_steps;
            log.record(trainer.finished(), env_steps);
            trainer.finished().clear();
            if log.full() && !T::OBSERVES_LAST {
                break 'run;
            }
            if log.observer.stop_requested(trainer.current()) {
                stopped_early = true;
                break 'run;
            }
        }
    }
    trainer.outcome(log.episodes, stopped_early)
}

/// The DQN family: actors take turns; each sends a rollout of `rollout_len` steps per env into
/// the table, then the learner takes every step the rate limiter allows, then the next actor acts
/// on the new params. With one actor and `rollout_len = 1` this is the chapter's loop (append,
/// train, copy the target at episode end).
struct ValueTrainer<'c> {
    config: &'c ValidConfig,
    actors: Vec<ValueActor>,
    learner: DqnLearner,
    table: ReplayTable,
    limiter: RateLimiter,
    replay_rng: rand_pcg::Pcg64Mcg,
    batch: SampledBatch,
    transitions: Vec<Transition>,
    finished: Vec<EpisodeStats>,
    env_steps: u64,
    /// The last learner record (its losses carry over to the next).
    last: LearnerRecord,
    target_copies: TargetCopies,
}

impl<'c> ValueTrainer<'c> {
    fn new(config: &'c ValidConfig) -> Self {
        let replay = config.replay();
        let params = initial_params(config);
        let actors = (0..config.actors)
            .map(|i| ValueActor::new(config, i, &params))
            .collect();
        Self {
            config,
            actors,
            learner: DqnLearner::new(config, params),
            table: ReplayTable::new(replay.capacity, replay.prioritization),
            limiter: replay.limiter,
            replay_rng: seeds::rng(config.seed, Stream::Replay, 0),
            batch: SampledBatch::default(),
            transitions: Vec::new(),
            finished: Vec::new(),
            env_steps: 0,
            last: LearnerRecord::default(),
            target_copies: TargetCopies::new(),
        }
    }
}

impl Trainer for ValueTrainer<'_> {
    const OBSERVES_LAST: bool = false;

    fn turns(&self) -> usize {
        self.actors.len()
    }

    fn turn(&mut self, i: usize, log: &mut EpisodeLog) {
        let d = &self.config.dqn;
        let (learner, table, last) = (&mut self.learner, &mut self.table, &mut self.last);
        let actor = &mut self.actors[i];
        if actor.params_version() != learner.learner_steps() {
            actor.set_params(learner.params(), learner.learner_steps());
        }
        let steps_before = actor.env_steps();
        for _ in 0..d.rollout_len {
            actor.step(&mut self.transitions, &mut self.finished);
        }
        // Not the transitions: n-step ones leave the actor late.
        self.env_steps += actor.env_steps() - steps_before;
        for t in self.transitions.drain(..) {
            table.insert(t);
        }
        while learner.learner_steps() < self.limiter.allowed_learner_steps(table.inserted()) {
            let beta = per_beta(d.per_beta_start, d.per_beta_steps, learner.learner_steps());
            table.sample(d.batch_size, beta, &mut self.replay_rng, &mut self.batch);
            let stats = learner.step(&self.batch);
            table.update_priorities(&self.batch.keys, learner.td_errors());
            last.loss = stats.loss;
            last.mean_q = Some(stats.mean_q);
            last.grad_norm = Some(stats.grad_norm);
            if learner.learner_steps().is_multiple_of(VALUE_LOG_EVERY) {
                last.learner_steps = learner.learner_steps();
                last.env_steps = self.env_steps;
                last.episodes = log.episodes;
                last.epsilon = Some(actor.current_epsilon());
                log.observer.learner(last);
            }
        }
        // Copies of the target at the same point are one copy: once however many ended.
        if !self.finished.is_empty() {
            self.target_copies
                .on_round_with_episode_ends(self.limiter.allowed_learner_steps(table.inserted()));
        }
        for _ in 0..self.target_copies.due(learner.learner_steps()) {
            learner.on_episode_end();
        }
    }

    fn finished(&mut self) -> &mut Vec<EpisodeStats> {
        &mut self.finished
    }

    fn current(&self) -> Current<'_> {
        Current {
            params: self.learner.params(),
            params_version: self.learner.learner_steps(),
            env_steps: self.env_steps,
        }
    }

    fn outcome(self, episodes: u64, stopped_early: bool) -> Outcome {
        Outcome {
            params: self.learner.params().to_vec(),
            episodes,
            env_steps: self.env_steps,
            learner_steps: self.learner.learner_steps(),
            stopped_early,
        }
    }
}

/// SAC and TD3: actors take turns, each steps its envs once into the table, then the learner
/// takes every step the rate limiter allows (`updates_per_step` per env step once
/// `learning_starts` transitions are in), and the next actor acts on the new params. With one
/// actor of one env this is Stable-Baselines3's loop (`train_freq` 1, `gradient_steps` 1).
struct ContinuousTrainer {
    actors: Vec<ContinuousActor>,
    learner: OffPolicyLearner,
    table: ReplayTable<Continuous>,
    limiter: RateLimiter,
    batch_size: usize,
    replay_rng: rand_pcg::Pcg64Mcg,
    batch: SampledBatch<Continuous>,
    transitions: Vec<Transition<Continuous>>,
    finished: Vec<EpisodeStats>,
    env_steps: u64,
    last: LearnerRecord,
}

impl ContinuousTrainer {
    fn new(config: &ValidConfig) -> Self {
        let params = initial_params(config);
        let actors = (0..config.actors)
            .map(|i| ContinuousActor::new(config, i, &params))
            .collect();
        let learner = OffPolicyLearner::new(config, params);
        let replay = config.replay();
        Self {
            actors,
            learner,
            table: ReplayTable::new(replay.capacity, None),
            limiter: replay.limiter,
            batch_size: replay.batch_size,
            replay_rng: seeds::rng(config.seed, Stream::Replay, 0),
            batch: SampledBatch::default(),
            transitions: Vec::new(),
            finished: Vec::new(),
            env_steps: 0,
            last: LearnerRecord::default(),
        }
    }
}

impl Trainer for ContinuousTrainer {
    const OBSERVES_LAST: bool = false;

    fn turns(&self) -> usize {
        self.actors.len()
    }

    fn turn(&mut self, i: usize, log: &mut EpisodeLog) {
        let (learner, table, last) = (&mut self.learner, &mut self.table, &mut self.last);
        let actor = &mut self.actors[i];
        if actor.params_version() != learner.learner_steps() {
            actor.set_params(learner.params(), learner.learner_steps());
        }
        let steps_before = actor.env_steps();
        actor.step(&mut self.transitions, &mut self.finished);
        self.env_steps += actor.env_steps() - steps_before;
        for t in self.transitions.drain(..) {
            table.insert(t);
        }
        while learner.learner_steps() < self.limiter.allowed_learner_steps(table.inserted()) {
            table.sample(self.batch_size, 0.0, &mut self.replay_rng, &mut self.batch);
            learner.step(&self.batch, last);
            if learner.learner_steps().is_multiple_of(VALUE_LOG_EVERY) {
                last.learner_steps = learner.learner_steps();
                last.env_steps = self.env_steps;
                last.episodes = log.episodes;
                log.observer.learner(last);
            }
        }
    }

    fn finished(&mut self) -> &mut Vec<EpisodeStats> {
        &mut self.finished
    }

    fn current(&self) -> Current<'_> {
        Current {
            params: self.learner.params(),
            params_version: self.learner.learner_steps(),
            env_steps: self.env_steps,
        }
    }

    fn outcome(self, episodes: u64, stopped_early: bool) -> Outcome {
        Outcome {
            params: self.learner.params().to_vec(),
            episodes,
            env_steps: self.env_steps,
            learner_steps: self.learner.learner_steps(),
            stopped_early,
        }
    }
}

/// What the policy-gradient trainers share: the learner's params and Adam, the actors, the
/// gradient buffers and the run's counters.
struct PgRun<'c, P: PgActor = PolicyActor> {
    config: &'c ValidConfig,
    params: Vec<f32>,
    actors: Vec<P>,
    adam: Adam,
    pw: PgWorkspace<P::Action>,
    grads: Vec<f32>,
    finished: Vec<EpisodeStats>,
    env_steps: u64,
    version: u64,
    /// The asynchronous trainers' largest policy lag since the last learner record.
    lag_max: u64,
}

impl<'c, P: PgActor> PgRun<'c, P> {
    fn new(config: &'c ValidConfig) -> Self {
        let params = initial_params(config);
        let actors = (0..config.actors)
            .map(|i| P::in_life(config, i, &params, Life::default()))
            .collect();
        Self {
            config,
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

    /// The learner record of step `version`, when one is due. `lag` (none in the synchronous
    /// families): the step's data's policy lag; the largest since the last record goes with it
    /// and starts again from 0.
    fn report(&mut self, log: &mut EpisodeLog, stats: &pg::PgStats, lag: Option<PolicyLag>) {
        if let Some(step) = lag {
            self.lag_max = self.lag_max.max(step.max);
        }
        if self.version.is_multiple_of(PG_LOG_EVERY) {
            log.observer.learner(&LearnerRecord {
                learner_steps: self.version,
                env_steps: self.env_steps,
                episodes: log.episodes,
                loss: stats.policy_loss,
                value_loss: stats.value_loss,
                entropy: stats.entropy,
                policy_lag: lag.map_or(0.0, |step| step.mean),
                policy_lag_max: lag.map(|_| std::mem::take(&mut self.lag_max) as f64),
                ..LearnerRecord::default()
            });
        }
    }

    fn current(&self) -> Current<'_> {
        Current {
            params: &self.params,
            params_version: self.version,
            env_steps: self.env_steps,
        }
    }

    fn outcome(self, episodes: u64, stopped_early: bool) -> Outcome {
        Outcome {
            params: self.params,
            episodes,
            env_steps: self.env_steps,
            learner_steps: self.version,
            stopped_early,
        }
    }
}

/// A3C: actors take turns; each takes the latest params, collects a rollout, computes its
/// gradient, and the learner applies it at once.
struct A3cTrainer<'c>(PgRun<'c>);

impl<'c> A3cTrainer<'c> {
    fn new(config: &'c ValidConfig) -> Self {
        Self(PgRun::new(config))
    }
}

impl Trainer for A3cTrainer<'_> {
    const OBSERVES_LAST: bool = false;

    fn turns(&self) -> usize {
        self.0.actors.len()
    }

    fn turn(&mut self, i: usize, log: &mut EpisodeLog) {
        let run = &mut self.0;
        let config = run.config;
        let actor = &mut run.actors[i];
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
        run.adam.step(&mut run.params, &run.grads);
        run.version += 1;
        let lag = PolicyLag {
            mean: lag as f64,
            max: lag,
        };
        run.report(log, &stats, Some(lag));
    }

    fn finished(&mut self) -> &mut Vec<EpisodeStats> {
        &mut self.0.finished
    }

    fn current(&self) -> Current<'_> {
        self.0.current()
    }

    fn outcome(self, episodes: u64, stopped_early: bool) -> Outcome {
        self.0.outcome(episodes, stopped_early)
    }
}

/// IMPALA: actors take turns; each takes the latest params and collects a trajectory, which the
/// learner takes at once; every `impala.batch_trajectories` trajectories it takes one V-trace
/// step on them, in the order taken. A trajectory's episodes are reported once it is taken.
struct ImpalaTrainer<'c> {
    run: PgRun<'c>,
    impala: ImpalaConfig,
    batch: Vec<Rollout>,
}

impl<'c> ImpalaTrainer<'c> {
    fn new(config: &'c ValidConfig) -> Self {
        let impala = config
            .impala
            .expect("a validated IMPALA config has its [impala] settings");
        Self {
            run: PgRun::new(config),
            impala,
            batch: Vec::with_capacity(impala.batch_trajectories),
        }
    }
}

impl Trainer for ImpalaTrainer<'_> {
    const OBSERVES_LAST: bool = false;

    fn turns(&self) -> usize {
        self.run.actors.len()
    }

    fn turn(&mut self, i: usize, log: &mut EpisodeLog) {
        let run = &mut self.run;
        let config = run.config;
        let actor = &mut run.actors[i];
        actor.set_params(&run.params, run.version);
        let trajectory = collect_rollout(actor, i, config.pg.rollout_len, &mut run.finished);
        run.env_steps += trajectory.transitions.len() as u64;
        self.batch.push(trajectory);
        if self.batch.len() == self.impala.batch_trajectories {
            let lag = PolicyLag::of(&self.batch, run.version);
            let refs: Vec<&Rollout> = self.batch.iter().collect();
            let stats = pg::impala_update(
                config,
                &self.impala,
                &mut run.pw,
                pg::Trained {
                    params: &mut run.params,
                    adam: &mut run.adam,
                },
                &refs,
                &mut run.grads,
            );
            run.version += 1;
            run.report(log, &stats, Some(lag));
            self.batch.clear();
        }
    }

    fn finished(&mut self) -> &mut Vec<EpisodeStats> {
        &mut self.run.finished
    }

    fn current(&self) -> Current<'_> {
        self.run.current()
    }

    fn outcome(self, episodes: u64, stopped_early: bool) -> Outcome {
        self.run.outcome(episodes, stopped_early)
    }
}

/// The barrier (A2C, PPO, REINFORCE): a round is one turn of all actors — each collects one
/// rollout at the current params version (REINFORCE: `episodes_per_update` complete episodes) —
/// then one update on their union, in actor order, and every actor takes the new params.
struct BarrierTrainer<'c, P: PgActor = PolicyActor> {
    run: PgRun<'c, P>,
    /// REINFORCE's collectors of whole episodes, one per actor (none for A2C and PPO).
    collectors: Vec<EpisodeCollector<P::Action>>,
    /// The learner's own stream (REINFORCE's and PPO's shuffles).
    rng: rand_pcg::Pcg64Mcg,
}

impl<'c, P: PgActor> BarrierTrainer<'c, P> {
    fn new(config: &'c ValidConfig) -> Self {
        let run = PgRun::<P>::new(config);
        let collectors = if config.algo == Algo::Reinforce {
            run.actors
                .iter()
                .map(|a| EpisodeCollector::new(a.n_envs()))
                .collect()
        } else {
            Vec::new()
        };
        Self {
            run,
            collectors,
            rng: seeds::rng(config.seed, Stream::Learner, 0),
        }
    }
}

impl<P: PgActor> Trainer for BarrierTrainer<'_, P> {
    const OBSERVES_LAST: bool = true;

    fn turns(&self) -> usize {
        1
    }

    fn turn(&mut self, _: usize, log: &mut EpisodeLog) {
        let run = &mut self.run;
        let config = run.config;
        let stats = if config.algo == Algo::Reinforce {
            let mut episodes = Vec::new();
            for (actor, collector) in run.actors.iter_mut().zip(&mut self.collectors) {
                let before = actor.env_steps();
                episodes.extend(collect_episodes(
                    actor,
                    collector,
                    config.pg.episodes_per_update,
                    &mut run.finished,
                ));
                run.env_steps += actor.env_steps() - before;
            }
            pg::reinforce_update(
                config,
                &mut run.pw,
                &mut run.params,
                &mut run.adam,
                &episodes,
                &mut self.rng,
                &mut run.grads,
            )
        } else {
            let mut rollouts = Vec::with_capacity(run.actors.len());
            for (i, actor) in run.actors.iter_mut().enumerate() {
                let rollout = collect_rollout(actor, i, config.pg.rollout_len, &mut run.finished);
                run.env_steps += rollout.transitions.len() as u64;
                rollouts.push(rollout);
            }
            let refs: Vec<&Rollout<P::Action>> = rollouts.iter().collect();
            pg::rollout_update(
                config,
                &mut run.pw,
                pg::Trained {
                    params: &mut run.params,
                    adam: &mut run.adam,
                },
                &refs,
                &mut self.rng,
                &mut run.grads,
            )
        };
        run.version += 1;
        for actor in &mut run.actors {
            actor.set_params(&run.params, run.version);
        }
        run.report(log, &stats, None);
    }

    fn finished(&mut self) -> &mut Vec<EpisodeStats> {
        &mut self.run.finished
    }

    fn current(&self) -> Current<'_> {
        self.run.current()
    }

    fn outcome(self, episodes: u64, stopped_early: bool) -> Outcome {
        self.run.outcome(episodes, stopped_early)
    }
}
