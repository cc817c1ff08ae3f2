//! What the policy-gradient families' learners (A3C, the barrier, IMPALA) share: the params and
//! Adam, restored from the run's checkpoint when the learner resumes it, and the run's counters
//! from where this learner took the run over.

use super::checkpointing::{LearnerState, restored_adam};
use super::shell::Shell;

/// A policy-gradient learner's params, optimiser and counters.
pub(super) struct PgState {
    pub params: Vec<f32>,
    pub adam: nn::Adam,
    /// The run's learner steps: the params version.
    pub version: u64,
    /// The run's env steps, as the messages learned from count them.
    pub env_steps: u64,
    /// Learner steps when this learner started (acks count from there: the actors' message
    /// numbers start at 0 with it).
    pub base_steps: u64,
}

impl PgState {
    /// Fresh params and Adam, or the shell's checkpoint's; returns the checkpoint's learner RNG
    /// too, if it has one (REINFORCE's and PPO's shuffles).
    pub fn open(shell: &mut Shell) -> (Self, Option<rand_pcg::Pcg64Mcg>) {
        let config = &shell.ctx().config;
        let base = shell.base();
        let mut state = Self {
            params: rl::init::initial_params(config),
            adam: rl::init::make_adam(config),
            version: base.learner_steps,
            env_steps: base.env_steps,
            base_steps: base.learner_steps,
        };
        let mut rng = None;
        if let Some(cp) = shell.take_resumed() {
            state.params.copy_from_slice(&cp.params);
            state.adam = restored_adam(config, &cp);
            rng = cp.rng;
        }
        (state, rng)
    }

    /// Its state for a checkpoint (no target network, no ε), with the learner's own RNG where it
    /// has one and the messages its channel rejected.
    pub fn checkpoint<'s>(
        &'s self,
        rng: Option<&'s rand_pcg::Pcg64Mcg>,
        rejected: u64,
    ) -> LearnerState<'s> {
        LearnerState {
            learner_steps: self.version,
            env_steps: self.env_steps,
            params: &self.params,
            target: None,
            adam: &self.adam,
            rng,
            epsilon: None,
            off_policy: None,
            rejected,
        }
    }
}
