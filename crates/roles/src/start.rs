//! What starts a role: one of a run's roles, run to its end.

use rundir::run_log::NoProgress;

use crate::role::{Role, RoleOptions, RunContext};

/// Runs `role` of the run to its end (the learner writes the run's summary; the others report
/// in their logs).
pub fn run(role: Role, ctx: &RunContext, options: &RoleOptions) -> anyhow::Result<()> {
    crate::role::catching_env_failures(|| run_role(role, ctx, options))
}

fn run_role(role: Role, ctx: &RunContext, options: &RoleOptions) -> anyhow::Result<()> {
    match role {
        Role::Learner => {
            let summary = crate::learner::run(ctx, options, &mut NoProgress)?;
            tracing::info!(
                episodes = summary.episodes,
                solved_episode = summary.solved_episode,
                eval_return_mean = summary.eval_return_mean,
                "run finished; summary written"
            );
        }
        Role::Actor(k) => {
            crate::actor::run(ctx, k, options)?;
        }
        Role::ReplayServer => {
            crate::replay_server::run(ctx, options)?;
        }
    }
    Ok(())
}
