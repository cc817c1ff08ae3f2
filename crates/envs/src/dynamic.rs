//! Envs behind a box: a registered env's batch ([`DynBatch`]: one virtual call per batch step)
//! and one env of any kind ([`DynEnv`]: evaluation and pictures, one step between two forward
//! passes). Fulcrum's own dynamics implement both; a Gymnasium env's Python worker too
//! ([`crate::gym`]).

use crate::Dynamics;
use crate::action::{Action, Actions, EnvAction};
use crate::batch::{Batch, FinishedEpisode};
use crate::env::{Env, Step};
use crate::observation::Observation;

/// A batch of a registered env, behind a box: [`Batch`]'s methods.
pub trait DynBatch: Send + std::fmt::Debug {
    /// [`Batch::len`].
    fn len(&self) -> usize;
    /// [`Batch::is_empty`].
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// [`Batch::step`], with one action per env of the env's space (another space's actions are
    /// a bug of the caller).
    fn step(&mut self, actions: Actions<'_>);
    /// [`Batch::obs`].
    fn obs(&self) -> &[f32];
    /// [`Batch::final_obs`].
    fn final_obs(&self) -> &[f32];
    /// [`Batch::rewards`].
    fn rewards(&self) -> &[f32];
    /// [`Batch::terminated`].
    fn terminated(&self) -> &[bool];
    /// [`Batch::truncated`].
    fn truncated(&self) -> &[bool];
    /// [`Batch::finished`].
    fn finished(&self) -> &[FinishedEpisode];
    /// A copy in a box of its own.
    fn clone_box(&self) -> Box<dyn DynBatch>;
}

impl<D: Dynamics> DynBatch for Batch<D> {
    fn len(&self) -> usize {
        Batch::len(self)
    }
    fn step(&mut self, actions: Actions<'_>) {
        self.step_each(|i| {
            D::Action::of_batch(actions, i).unwrap_or_else(|| {
                panic!(
                    "{} takes {} actions, one per env",
                    D::ID,
                    D::ACTIONS.describe()
                )
            })
        });
    }
    fn obs(&self) -> &[f32] {
        Batch::obs(self)
    }
    fn final_obs(&self) -> &[f32] {
        Batch::final_obs(self)
    }
    fn rewards(&self) -> &[f32] {
        Batch::rewards(self)
    }
    fn terminated(&self) -> &[bool] {
        Batch::terminated(self)
    }
    fn truncated(&self) -> &[bool] {
        Batch::truncated(self)
    }
    fn finished(&self) -> &[FinishedEpisode] {
        Batch::finished(self)
    }
    fn clone_box(&self) -> Box<dyn DynBatch> {
        Box::new(self.clone())
    }
}

impl Clone for Box<dyn DynBatch> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}

/// One env of any dynamics, behind a box: [`Env`]'s methods with the observation as an
/// [`Observation`].
pub trait DynEnv: Send + std::fmt::Debug {
    /// [`Env::reset`]: a fresh stream from `seed`, then a new initial state.
    fn reset(&mut self, seed: u64) -> Observation;
    /// [`Env::reset_unseeded`].
    fn reset_unseeded(&mut self) -> Observation;
    /// [`Env::step`].
    fn step(&mut self, action: Action) -> Step<Observation>;
    /// [`Env::obs`].
    fn obs(&self) -> Observation;
    /// [`Env::state`], as its float64 components.
    fn state(&self) -> &[f64];
    /// A copy in a box of its own.
    fn clone_box(&self) -> Box<dyn DynEnv>;
}

impl<D: Dynamics> DynEnv for Env<D> {
    fn reset(&mut self, seed: u64) -> Observation {
        Observation::new(Env::reset(self, seed).as_ref())
    }
    fn reset_unseeded(&mut self) -> Observation {
        Observation::new(Env::reset_unseeded(self).as_ref())
    }
    fn step(&mut self, action: Action) -> Step<Observation> {
        let action = D::Action::from_action(&action).unwrap_or_else(|| {
            panic!(
                "{} takes {} actions, not {action:?}",
                D::ID,
                D::ACTIONS.describe()
            )
        });
        let step = Env::step(self, action);
        Step {
            obs: Observation::new(step.obs.as_ref()),
            reward: step.reward,
            terminated: step.terminated,
            truncated: step.truncated,
        }
    }
    fn obs(&self) -> Observation {
        Observation::new(Env::obs(self).as_ref())
    }
    fn state(&self) -> &[f64] {
        Env::state(self).as_ref()
    }
    fn clone_box(&self) -> Box<dyn DynEnv> {
        Box::new(self.clone())
    }
}

impl Clone for Box<dyn DynEnv> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}
