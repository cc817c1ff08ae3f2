//! IMPALA's learner loop: takes trajectories from any actors as they arrive, one V-trace step on
//! every `impala.batch_trajectories` of them in the order taken, params published whenever it took
//! some; a trajectory's episodes are logged once it is taken, as `rl::local` logs them. Actors
//! never wait for an update: their ack counts the trajectories taken (a copy of one taken is
//! dropped; one that never came counts as taken).

use ipc::rollouts::{Layout, RolloutReceiver};
use rl::Rollout;
use rl::pacing::{Arrival, Arrivals, PolicyLag};
use rl::pg::{self, PgWorkspace};
use rl::record::{LearnerRecord, PG_LOG_EVERY};

use super::Trained;
use super::checkpointing::{LearnerState, restored_adam};
use super::hub::Hub;
use crate::wire;

pub(super) fn train(hub: &mut Hub) -> anyhow::Result<Trained> {
    let ctx = hub.ctx;
    let config = &ctx.config;
    let impala = config
        .impala
        .expect("a validated IMPALA config has its [impala] settings");
    let mut trajectories_in = RolloutReceiver::new(
        &hub.node,
        &ctx.run,
        ctx.rollout_limits(ctx.rollout_records()),
    )?;
    let mut params = rl::init::initial_params(config);
    let mut adam = rl::init::make_adam(config);
    let mut pw = PgWorkspace::new(config);
    let mut grads = vec![0.0f32; params.len()];
    if let Some(cp) = hub.resumed.take() {
        params.copy_from_slice(&cp.params);
        adam = restored_adam(config, &cp);
    }
    let base_steps = hub.base.learner_steps;
    let mut version = base_steps;
    let mut env_steps = hub.base.env_steps;
    // Trajectories this learner took (the actors' message numbers start at 0 with it).
    let mut taken_total = 0u64;
    let mut batch: Vec<Rollout> = Vec::with_capacity(impala.batch_trajectories);
    let mut seen = Arrivals::new(config.actors);
    let obs_dim = config.env.obs_dim();
    hub.offer_checkpoint(&state(&params, &adam, (version, env_steps, 0)));
    hub.publish(&params, version, 0, env_steps)?;
    let mut arrived: Vec<(Rollout, u64)> = Vec::new();
    // The largest lag since the last learner record.
    let mut lag_max = 0u64;
    // Valid rollouts that are no trajectory (whole episodes, stand-alone transitions): another
    // family's actor, or a broken one.
    let mut misshapen = 0u64;
    loop {
        let drained = trajectories_in.drain(|h, records, layout| {
            let actor = h.actor_idx as usize;
            if layout != Layout::TimeMajor {
                misshapen += 1;
                if misshapen == 1 {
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
                transitions: records
                    .iter()
                    .map(|r| wire::from_record(r, obs_dim))
                    .collect(),
            };
            arrived.push((trajectory, h.seq));
        })?;
        if drained > 0 {
            hub.heard_from_actors();
        }
        let mut records = Vec::new();
        let mut taken_seqs = Vec::with_capacity(arrived.len());
        for (trajectory, seq) in arrived.drain(..) {
            env_steps += trajectory.transitions.len() as u64;
            taken_seqs.push((trajectory.actor_idx, seq, env_steps));
            batch.push(trajectory);
            taken_total += 1;
            if batch.len() < impala.batch_trajectories {
                continue;
            }
            let lag = PolicyLag::of(&batch, version);
            lag_max = lag_max.max(lag.max);
            let refs: Vec<&Rollout> = batch.iter().collect();
            let stats = pg::impala_update(
                config,
                &impala,
                &mut pw,
                (&mut params, &mut adam),
                &refs,
                &mut grads,
            );
            batch.clear();
            version += 1;
            if version.is_multiple_of(PG_LOG_EVERY) {
                records.push(LearnerRecord {
                    learner_steps: version,
                    env_steps,
                    loss: stats.policy_loss,
                    value_loss: stats.value_loss,
                    entropy: stats.entropy,
                    policy_lag: lag.mean,
                    policy_lag_max: Some(std::mem::take(&mut lag_max) as f64),
                    ..LearnerRecord::default()
                });
            }
        }
        if !taken_seqs.is_empty() {
            // Every trajectory taken, and every one lost on its way, is consumed: that is the
            // actors' ack.
            hub.lost_on_the_way(seen.skipped());
            let acked = taken_total + seen.skipped();
            hub.publish(&params, version, acked, env_steps)?;
            let rejected = trajectories_in.rejected().total() + misshapen;
            hub.checkpoint_if_due(version, || {
                state(&params, &adam, (version, env_steps, rejected))
            });
        }
        for mut r in records {
            r.episodes = hub.log.episodes();
            let rejected = hub.rejected() + trajectories_in.rejected().total() + misshapen;
            hub.learner_record(&r, rejected);
        }
        // A trajectory's episodes were sent before it: log them once it is taken, as rl::local.
        hub.receive_episodes()?;
        for (actor, seq, steps) in taken_seqs {
            hub.log_actor_upto(actor, seq, steps);
        }
        if hub.done()? {
            break;
        }
        if drained == 0 {
            hub.wait()?;
        }
    }
    let rejected = trajectories_in.rejected().total() + misshapen;
    Ok(Trained::at(
        hub,
        &state(&params, &adam, (version, env_steps, rejected)),
    ))
}

/// The IMPALA learner's state at (learner steps, env steps, messages rejected). The trajectories
/// of a batch not yet full are not in it: a resumed run's actors are new processes, whose
/// trajectories fill the batch again.
fn state<'s>(params: &'s [f32], adam: &'s nn::Adam, counts: (u64, u64, u64)) -> LearnerState<'s> {
    LearnerState::policy_gradient(params, adam, None, counts)
}
