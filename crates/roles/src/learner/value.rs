//! The DQN family's learner loop: batches from the replay server, one TD step each, priorities
//! back, the target copied on schedule, params out when an actor can use them.
//!
//! The episodes the actors report are logged as they arrive (the data reaches the learner through
//! the replay server, not in rounds). The target copy at episode ends happens once the learner
//! steps allowed by the data up to that episode are done, as in `rl::local`.

use ipc::replay::MAX_BATCHES_PER_ANSWER;
use rl::dqn::DqnLearner;
use rl::pacing::Publication;
use rl::record::{LearnerRecord, VALUE_LOG_EVERY};
use rl::replay::SampledBatch;
use rl::schedule::epsilon;

use super::Trained;
use super::checkpointing::{LearnerState, restored_adam};
use super::hub::Hub;
use super::replay_feed::ReplayFeed;

pub(super) fn train(hub: &mut Hub) -> anyhow::Result<Trained> {
    let config = &hub.ctx.config;
    let d = &config.dqn;
    let lockstep = hub.opts.lockstep;
    let mut feed = ReplayFeed::open(hub)?;
    let mut learner = DqnLearner::new(config, rl::init::initial_params(config));
    if let Some(cp) = hub.resumed.take() {
        let target = cp.target.as_deref().unwrap_or(&cp.params);
        learner.restore(
            &cp.params,
            target,
            &restored_adam(config, &cp),
            cp.learner_steps,
        );
    }
    hub.offer_checkpoint(&state(&learner, d, feed.env_steps(), 0));
    hub.publish(
        learner.params(),
        learner.learner_steps(),
        0,
        feed.env_steps(),
    )?;
    let mut batches = vec![SampledBatch::default(); MAX_BATCHES_PER_ANSWER as usize];
    let mut publication = Publication::new();
    let mut last = LearnerRecord::default();
    loop {
        hub.receive_episodes()?;
        hub.log_all_pending(None);
        if hub.done()? {
            break;
        }
        let Some(answer) = feed.next_answer(hub, learner.learner_steps(), &mut batches)? else {
            continue;
        };
        hub.lost_on_the_way(feed.messages_lost());
        let env_steps = feed.env_steps();
        for batch in &batches[..answer.n_batches] {
            let stats = learner.step(batch);
            if d.prioritized {
                feed.send_priorities(&batch.keys, learner.td_errors())?;
            }
            for _ in 0..feed.target_copies_due(learner.learner_steps()) {
                learner.on_episode_end();
            }
            last.loss = stats.loss;
            last.mean_q = Some(stats.mean_q);
            last.grad_norm = Some(stats.grad_norm);
            last.policy_lag = learner
                .learner_steps()
                .saturating_sub(answer.params_version + 1) as f64;
            if learner.learner_steps().is_multiple_of(VALUE_LOG_EVERY) {
                last.learner_steps = learner.learner_steps();
                last.env_steps = env_steps;
                last.episodes = hub.log.episodes();
                last.epsilon = state(&learner, d, env_steps, 0).epsilon;
                hub.learner_record(&last, hub.rejected() + feed.rejected());
            }
            hub.checkpoint_if_due(learner.learner_steps(), || {
                state(&learner, d, env_steps, feed.rejected())
            });
        }
        if answer.caught_up() {
            for _ in 0..feed.target_copies_due(learner.learner_steps()) {
                learner.on_episode_end();
            }
        }
        let (version, acked) = (learner.learner_steps(), feed.acked(learner.learner_steps()));
        if publication.due(version, acked, answer.caught_up(), lockstep) {
            hub.publish(learner.params(), version, acked, env_steps)?;
            publication.published(version, acked);
        }
        if answer.caught_up() {
            hub.wait()?;
        }
    }
    feed.log_summary(learner.learner_steps());
    let env_steps = feed.env_steps().max(hub.actor_env_total());
    Ok(Trained::at(
        hub,
        &state(&learner, d, env_steps, feed.rejected()),
    ))
}

/// A DQN-family learner's state when the run has taken `env_steps`.
fn state<'s>(
    learner: &'s DqnLearner,
    d: &rl::config::DqnConfig,
    env_steps: u64,
    rejected: u64,
) -> LearnerState<'s> {
    LearnerState {
        learner_steps: learner.learner_steps(),
        env_steps,
        params: learner.params(),
        target: Some(learner.target()),
        adam: learner.adam(),
        rng: None,
        epsilon: Some(epsilon(
            &d.epsilon,
            match d.epsilon.clock {
                rl::config::ScheduleClock::EnvSteps => env_steps,
                rl::config::ScheduleClock::LearnerSteps => learner.learner_steps(),
            },
        )),
        rejected,
    }
}
