//! A3C's learner loop: applies each actor's gradient as it arrives (asynchronous), publishes
//! params after each drain, and logs a gradient's episodes once it is applied, as `rl::local`.
//! A copy of a gradient it applied (sent again when its ack stalled) is dropped; one that never
//! came (a number its actor skipped) is counted as consumed in the ack.

use ipc::gradients;
use rl::pacing::{Arrival, Arrivals};
use rl::record::{LearnerRecord, PG_LOG_EVERY};

use super::Trained;
use super::checkpointing::{LearnerState, restored_adam};
use super::hub::Hub;

pub(super) fn train(hub: &mut Hub) -> anyhow::Result<Trained> {
    let ctx = hub.ctx;
    let config = &ctx.config;
    let mut gradients_in = gradients::receiver(&hub.node, &ctx.run, ctx.expect, config.actors)?;
    let mut params = rl::init::initial_params(config);
    let mut adam = rl::init::make_adam(config);
    if let Some(cp) = hub.resumed.take() {
        params.copy_from_slice(&cp.params);
        adam = restored_adam(config, &cp);
    }
    // Acks count the gradients this learner applied (the actors' message numbers start at 0
    // with it).
    let base_steps = hub.base.learner_steps;
    let mut version = base_steps;
    let mut env_steps = hub.base.env_steps;
    hub.offer_checkpoint(&state(&params, &adam, (version, env_steps, 0)));
    hub.publish(&params, version, 0, env_steps)?;
    let mut seen = Arrivals::new(config.actors);
    // The largest lag since the last learner record.
    let mut lag_max = 0u64;
    loop {
        let mut records = Vec::new();
        let mut applied_seqs = Vec::new();
        let taken = gradients_in.drain(|h, grads, ()| {
            if seen.take(h.actor_idx as usize, h.incarnation, h.seq) == Arrival::Copy {
                return;
            }
            let lag = version.saturating_sub(h.params_version);
            lag_max = lag_max.max(lag);
            adam.step(&mut params, grads);
            version += 1;
            env_steps += u64::from(h.n_transitions);
            applied_seqs.push((h.actor_idx as usize, h.seq, env_steps));
            if version.is_multiple_of(PG_LOG_EVERY) {
                records.push(LearnerRecord {
                    learner_steps: version,
                    env_steps,
                    loss: h.policy_loss,
                    value_loss: h.value_loss,
                    entropy: h.entropy,
                    policy_lag: lag as f64,
                    policy_lag_max: Some(std::mem::take(&mut lag_max) as f64),
                    ..LearnerRecord::default()
                });
            }
        })?;
        let applied = applied_seqs.len();
        if taken > 0 {
            hub.heard_from_actors();
        }
        if applied > 0 {
            // Every gradient applied, and every one lost on its way, is consumed: that is the
            // actors' ack.
            hub.lost_on_the_way(seen.skipped());
            let acked = version - base_steps + seen.skipped();
            hub.publish(&params, version, acked, env_steps)?;
            let rejected = gradients_in.rejected().total();
            hub.checkpoint_if_due(version, || {
                state(&params, &adam, (version, env_steps, rejected))
            });
        }
        for mut r in records {
            r.episodes = hub.log.episodes();
            let rejected = hub.rejected() + gradients_in.rejected().total();
            hub.learner_record(&r, rejected);
        }
        // A gradient's episodes were sent before it: log them once it is applied, as rl::local.
        hub.receive_episodes()?;
        for (actor, seq, steps) in applied_seqs {
            hub.log_actor_upto(actor, seq, steps);
        }
        if hub.done()? {
            break;
        }
        if taken == 0 {
            hub.wait()?;
        }
    }
    let rejected = gradients_in.rejected().total();
    Ok(Trained::at(
        hub,
        &state(&params, &adam, (version, env_steps, rejected)),
    ))
}

/// The A3C learner's state at (learner steps, env steps, messages rejected).
fn state<'s>(params: &'s [f32], adam: &'s nn::Adam, counts: (u64, u64, u64)) -> LearnerState<'s> {
    LearnerState::policy_gradient(params, adam, None, counts)
}
