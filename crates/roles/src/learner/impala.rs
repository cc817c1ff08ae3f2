//! IMPALA's learner: takes trajectories from any actors as they arrive, one V-trace step on every
//! `impala.batch_trajectories` of them in the order taken, params published after every turn that
//! took some; a trajectory's episodes are logged once it is taken, as `rl::local` logs them.
//! Actors never wait for an update: their ack counts the trajectories taken (a copy of one taken
//! is dropped; one that never came counts as taken).

use ipc::rollouts::{Layout, RolloutReceiver};
use rl::Rollout;
use rl::config::ImpalaConfig;
use rl::pacing::{Arrival, Arrivals, PolicyLag};
use rl::pg::{self, PgWorkspace};
use rl::record::{LearnerRecord, PG_LOG_EVERY};

use super::checkpointing::LearnerState;
use super::driver::{EpisodeRelease, FamilyLearner, Taken, Turn};
use super::pg_state::PgState;
use super::shell::Shell;
use crate::wire;

/// IMPALA's learner, its trajectories channel and the batch it fills.
pub(super) struct ImpalaLearner<'a> {
    config: &'a rl::Config,
    impala: ImpalaConfig,
    state: PgState,
    pw: PgWorkspace,
    grads: Vec<f32>,
    trajectories_in: RolloutReceiver,
    seen: Arrivals,
    /// The trajectories taken since the last V-trace step. Those of a batch not yet full are not
    /// in a checkpoint: a resumed run's actors are new processes, whose trajectories fill the
    /// batch again.
    batch: Vec<Rollout>,
    /// Trajectories that arrived in this turn, with their message numbers.
    arrived: Vec<(Rollout, u64)>,
    /// Trajectories this learner took (the actors' message numbers start at 0 with it).
    taken_total: u64,
    /// The largest policy lag since the last learner record.
    lag_max: u64,
    /// Valid rollouts that are no trajectory (whole episodes, stand-alone transitions): another
    /// family's actor, or a broken one.
    misshapen: u64,
}

impl<'a> ImpalaLearner<'a> {
    /// Opens the trajectories channel and the learner, resumed from the shell's checkpoint if it
    /// has one.
    pub fn open(shell: &mut Shell<'a, '_>) -> anyhow::Result<Self> {
        let ctx = shell.ctx();
        let config = &ctx.config;
        let impala = config
            .impala
            .expect("a validated IMPALA config has its [impala] settings");
        let trajectories_in = shell.rollout_receiver()?;
        let (state, _) = PgState::open(shell);
        Ok(Self {
            config,
            impala,
            grads: vec![0.0f32; state.params.len()],
            state,
            pw: PgWorkspace::new(config),
            trajectories_in,
            seen: Arrivals::new(config.actors),
            batch: Vec::with_capacity(impala.batch_trajectories),
            arrived: Vec::new(),
            taken_total: 0,
            lag_max: 0,
            misshapen: 0,
        })
    }
}

impl FamilyLearner for ImpalaLearner<'_> {
    const RELEASE: EpisodeRelease = EpisodeRelease::WithTheirMessage;

    fn turn(&mut self, turn: &mut Turn) -> anyhow::Result<()> {
        let Self {
            seen,
            arrived,
            misshapen,
            ..
        } = self;
        let drained = self.trajectories_in.drain(|h, records, layout| {
            let actor = h.actor_idx as usize;
            if layout != Layout::TimeMajor {
                *misshapen += 1;
                if *misshapen == 1 {
                    tracing::warn!(
                        actor,
                        ?layout,
                        "dropped a rollout that is no trajectory (IMPALA's are time-major)"
                    );
                }
                return;
            }
            if seen.take(actor, h.incarnation, h.seq) == Arrival::Copy {
                return;
            }
            let trajectory = Rollout {
                actor_idx: actor,
                params_version: h.params_version,
                n_envs: h.n_envs as usize,
                transitions: records.iter().map(wire::from_record).collect(),
            };
            arrived.push((trajectory, h.seq));
        })?;
        turn.heard = drained > 0;
        turn.wait = drained == 0;
        let state = &mut self.state;
        for (trajectory, seq) in self.arrived.drain(..) {
            state.env_steps += trajectory.transitions.len() as u64;
            turn.taken.push(Taken {
                actor: trajectory.actor_idx,
                seq,
                env_steps: state.env_steps,
            });
            self.batch.push(trajectory);
            self.taken_total += 1;
            if self.batch.len() < self.impala.batch_trajectories {
                continue;
            }
            let lag = PolicyLag::of(&self.batch, state.version);
            self.lag_max = self.lag_max.max(lag.max);
            let refs: Vec<&Rollout> = self.batch.iter().collect();
            let stats = pg::impala_update(
                self.config,
                &self.impala,
                &mut self.pw,
                pg::Trained {
                    params: &mut state.params,
                    adam: &mut state.adam,
                },
                &refs,
                &mut self.grads,
            );
            self.batch.clear();
            state.version += 1;
            if state.version.is_multiple_of(PG_LOG_EVERY) {
                turn.records.push(LearnerRecord {
                    learner_steps: state.version,
                    env_steps: state.env_steps,
                    loss: stats.policy_loss,
                    value_loss: stats.value_loss,
                    entropy: stats.entropy,
                    policy_lag: lag.mean,
                    policy_lag_max: Some(std::mem::take(&mut self.lag_max) as f64),
                    ..LearnerRecord::default()
                });
            }
        }
        if !turn.taken.is_empty() {
            // Every trajectory taken, and every one lost on its way, is consumed: that is the
            // actors' ack.
            let lost = self.seen.skipped();
            turn.lost = Some(lost);
            turn.publish = Some(self.taken_total + lost);
        }
        Ok(())
    }

    fn rejected(&self) -> u64 {
        self.trajectories_in.rejected().total() + self.misshapen
    }

    fn state(&self) -> LearnerState<'_> {
        self.state.checkpoint(None, self.rejected())
    }
}
