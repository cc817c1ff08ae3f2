//! Envs a program registers by name: a user's own [`Dynamics`], trained like a shipped env.
//!
//! `register::<MyEnv>("my-env")` before `cli::main()` makes `--env my-env` and `env = "my-env"`
//! mean `MyEnv` in that program and in every role it spawns (they are the same program). A
//! registered env's envs run behind a box: one virtual call per batch step, for those envs only
//! (the shipped ones keep their static dispatch).

use std::sync::RwLock;

use crate::batch::{Batch, FinishedEpisode};
use crate::env::Env;
use crate::kind::{DynEnv, EnvKind, MAX_OBS_DIM};
use crate::{ActionSpace, Dynamics};

/// Which registered env (an index into this program's registry).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RegisteredId(u16);

/// What the registry knows of an env.
#[derive(Debug)]
pub(crate) struct Spec {
    pub(crate) name: &'static str,
    pub(crate) gym_id: &'static str,
    pub(crate) obs_dim: usize,
    pub(crate) obs_bounds: &'static [(f32, f32)],
    pub(crate) n_actions: usize,
    pub(crate) max_episode_steps: u32,
    pub(crate) reward_threshold: f64,
    pub(crate) return_range: (f32, f32),
    pub(crate) make_batch: fn(usize, u64) -> Box<dyn DynBatch>,
    pub(crate) make_single: fn(u64) -> Box<dyn DynEnv>,
}

/// The most envs a program registers.
pub const MAX_REGISTERED: usize = 64;

static REGISTRY: RwLock<Vec<&'static Spec>> = RwLock::new(Vec::new());

/// Why an env cannot be registered.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RegisterError {
    /// The name is not 1 to 32 characters of `[a-z0-9-]`.
    #[error("env name {0:?}: use 1 to 32 characters of a-z, 0-9 and -")]
    Name(String),
    /// Another env has the name (or the Gymnasium id).
    #[error("env name {0:?} is taken: the envs are {1}")]
    Taken(String, String),
    /// The env's constants cannot be trained on.
    #[error("env {name:?}: {problem}")]
    Constants {
        /// The name given.
        name: String,
        /// What is wrong.
        problem: String,
    },
    /// The registry is full.
    #[error("at most {MAX_REGISTERED} envs can be registered")]
    Full,
}

fn make_batch<D: Dynamics<Action = u8>>(n_envs: usize, seed: u64) -> Box<dyn DynBatch> {
    Box::new(Batch::<D>::new(n_envs, seed))
}

fn make_single<D: Dynamics<Action = u8>>(seed: u64) -> Box<dyn DynEnv> {
    Box::new(Env::<D>::new(seed))
}

/// Registers `D` as the env called `name`, for this process: from now on `EnvKind::parse(name)`
/// is it, and config files and flags may name it. Refused: a name that is not 1 to 32 characters
/// of `[a-z0-9-]` or is another env's (or Gymnasium id), an observation wider than
/// [`MAX_OBS_DIM`], a space that is not `Discrete(1..=255)`, no time limit, no threshold or one
/// that is not finite (the solved test and `--until-solved` read it).
pub fn register<D: Dynamics<Action = u8>>(name: &str) -> Result<EnvKind, RegisterError> {
    let valid = !name.is_empty()
        && name.len() <= 32
        && name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-');
    if !valid {
        return Err(RegisterError::Name(name.to_owned()));
    }
    let constants = |problem: String| RegisterError::Constants {
        name: name.to_owned(),
        problem,
    };
    if !(1..=MAX_OBS_DIM).contains(&D::OBS_DIM) {
        return Err(constants(format!(
            "an observation of {} values (1 to {MAX_OBS_DIM} fit the wire)",
            D::OBS_DIM
        )));
    }
    let n_actions = match D::ACTIONS {
        ActionSpace::Discrete(n) if (1..=255).contains(&n) => n,
        ActionSpace::Discrete(n) => {
            return Err(constants(format!(
                "{n} actions (1 to 255: an action is a byte)"
            )));
        }
        ActionSpace::Box(_) => {
            return Err(constants(
                "a Box action space (a registered env is discrete: its actions are bytes)"
                    .to_owned(),
            ));
        }
    };
    let bounds_ok = D::OBS_BOUNDS.is_empty()
        || (D::OBS_BOUNDS.len() == D::OBS_DIM
            && D::OBS_BOUNDS.iter().all(|&(low, high)| low < high));
    if !bounds_ok {
        return Err(constants(format!(
            "observation bounds for {} of its {} components (give one `low < high` per component, ±∞ where unbounded, or none)",
            D::OBS_BOUNDS.len(),
            D::OBS_DIM
        )));
    }
    if D::MAX_EPISODE_STEPS == 0 {
        return Err(constants("a time limit of 0 steps".to_owned()));
    }
    let reward_threshold = match D::REWARD_THRESHOLD {
        Some(t) if t.is_finite() => t,
        Some(_) => return Err(constants("a threshold that is not finite".to_owned())),
        None => {
            return Err(constants(
                "no threshold (the solved test and --until-solved read it)".to_owned(),
            ));
        }
    };
    let mut registry = REGISTRY.write().unwrap_or_else(|e| e.into_inner());
    let taken = EnvKind::ALL
        .iter()
        .flat_map(|k| [k.name(), k.gym_id()])
        .chain(registry.iter().flat_map(|s| [s.name, s.gym_id]))
        .any(|n| n == name || n == D::ID);
    if taken {
        drop(registry);
        return Err(RegisterError::Taken(name.to_owned(), EnvKind::names()));
    }
    if registry.len() >= MAX_REGISTERED {
        return Err(RegisterError::Full);
    }
    let spec: &'static Spec = Box::leak(Box::new(Spec {
        name: Box::leak(name.to_owned().into_boxed_str()),
        gym_id: D::ID,
        obs_dim: D::OBS_DIM,
        obs_bounds: D::OBS_BOUNDS,
        n_actions,
        max_episode_steps: D::MAX_EPISODE_STEPS,
        reward_threshold,
        return_range: D::REWARD_BOUNDS.return_range(D::MAX_EPISODE_STEPS),
        make_batch: make_batch::<D>,
        make_single: make_single::<D>,
    }));
    registry.push(spec);
    Ok(EnvKind::Registered(RegisteredId(
        (registry.len() - 1) as u16,
    )))
}

/// The spec of a registered env (an id is only made by [`register`], so it is in the registry).
pub(crate) fn spec(id: RegisteredId) -> &'static Spec {
    let registry = REGISTRY.read().unwrap_or_else(|e| e.into_inner());
    registry[usize::from(id.0)]
}

/// Every registered env, in the order of registration.
pub(crate) fn registered() -> Vec<EnvKind> {
    let registry = REGISTRY.read().unwrap_or_else(|e| e.into_inner());
    (0..registry.len())
        .map(|i| EnvKind::Registered(RegisteredId(i as u16)))
        .collect()
}

/// A batch of a registered env, behind a box: [`Batch`]'s methods.
pub trait DynBatch: Send + std::fmt::Debug {
    /// [`Batch::len`].
    fn len(&self) -> usize;
    /// [`Batch::is_empty`].
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// [`Batch::step`].
    fn step(&mut self, actions: &[u8]);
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

impl<D: Dynamics<Action = u8>> DynBatch for Batch<D> {
    fn len(&self) -> usize {
        Batch::len(self)
    }
    fn step(&mut self, actions: &[u8]) {
        Batch::step(self, actions);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kind::Observation;
    use crate::seeding::Pcg64;

    /// A walk on a line from 0 to ±5, `WIDTH` copies of the position observed; `TAG` tells
    /// Gymnasium ids apart (a registered env's id must be its own too).
    #[derive(Debug, Clone, Copy)]
    struct Walk<const WIDTH: usize, const TAG: u8 = 0>;

    impl<const WIDTH: usize, const TAG: u8> Dynamics for Walk<WIDTH, TAG> {
        const ID: &'static str = match TAG {
            0 => "Walk-v0",
            1 => "Walk-v1",
            _ => "Walk-v2",
        };
        // TAG 2 declares bounds for one component only, whatever the width.
        const OBS_BOUNDS: &'static [(f32, f32)] = match TAG {
            2 => &[(-5.0, 5.0)],
            _ => &[],
        };
        const ACTIONS: ActionSpace = ActionSpace::Discrete(2);
        const OBS_DIM: usize = WIDTH;
        const MAX_EPISODE_STEPS: u32 = 20;
        const REWARD_THRESHOLD: Option<f64> = Some(0.5);
        const REWARD_BOUNDS: crate::RewardBounds = crate::RewardBounds::constant(0.0, 1.0);
        type Action = u8;
        type State = [f64; 1];
        type Obs = [f32; WIDTH];

        fn state_from(values: &[f64]) -> Option<[f64; 1]> {
            values.try_into().ok()
        }
        fn reset_state(_: &mut Pcg64) -> [f64; 1] {
            [0.0]
        }
        fn step(s: &[f64; 1], action: u8) -> [f64; 1] {
            [s[0] + if action == 1 { 1.0 } else { -1.0 }]
        }
        fn terminated(s: &[f64; 1]) -> bool {
            s[0].abs() >= 5.0
        }
        fn reward(_: &[f64; 1], _: u8, terminated: bool) -> f64 {
            if terminated { 1.0 } else { 0.0 }
        }
        fn observe(s: &[f64; 1]) -> [f32; WIDTH] {
            [s[0] as f32; WIDTH]
        }
    }

    #[test]
    fn a_registered_env_is_an_env_like_the_shipped_ones() {
        let kind = register::<Walk<2>>("test-walk").expect("registered");
        assert_eq!(EnvKind::parse("test-walk"), Ok(kind));
        assert!(EnvKind::all().contains(&kind));
        assert_eq!(
            (kind.name(), kind.gym_id(), kind.obs_dim(), kind.n_actions()),
            ("test-walk", "Walk-v0", 2, 2)
        );
        assert_eq!(kind.return_range(), (0.0, 1.0));
        // Its batch steps and resets as a Batch of it does.
        let mut batch = kind.batch(2, 0);
        assert_eq!(batch.kind(), kind);
        for _ in 0..5 {
            batch.step(crate::Actions::Discrete(&[1, 0]));
        }
        assert_eq!(batch.finished().len(), 2, "both walks reached ±5");
        assert_eq!(batch.obs(), &[0.0; 4], "and were reset");
        assert_eq!(batch.final_obs(), &[5.0, 5.0, -5.0, -5.0]);
        let copy = batch.clone();
        assert_eq!(copy.obs(), batch.obs());
        let mut env = kind.single(0);
        assert_eq!(env.kind(), kind);
        assert_eq!(
            env.step(crate::Action::Discrete(1)).obs,
            Observation::from([1.0, 1.0])
        );
        assert_eq!(env.state(), &[1.0]);
        // Config files name it.
        let text = serde_json::to_string(&kind).expect("serialises");
        assert_eq!(text, "\"test-walk\"");
        assert_eq!(
            serde_json::from_str::<EnvKind>(&text).expect("parses"),
            kind
        );
    }

    #[test]
    fn what_cannot_be_trained_on_is_refused_by_name() {
        assert_eq!(
            register::<Walk<1>>("Not A Name"),
            Err(RegisterError::Name("Not A Name".into()))
        );
        assert!(matches!(
            register::<Walk<1>>("cartpole"),
            Err(RegisterError::Taken(..))
        ));
        assert!(matches!(
            register::<Walk<1>>("CartPole-v1"),
            Err(RegisterError::Name(_))
        ));
        let err = register::<Walk<2, 2>>("test-half-bounded").expect_err("one bound of two");
        assert!(
            err.to_string()
                .contains("observation bounds for 1 of its 2 components"),
            "{err}"
        );
        let err = register::<Walk<9>>("test-wide").expect_err("too wide");
        assert!(err.to_string().contains("9 values (1 to 8"), "{err}");
        register::<Walk<1, 1>>("test-once").expect("registered");
        let err = register::<Walk<1, 1>>("test-once").expect_err("twice");
        assert!(err.to_string().contains("\"test-once\" is taken"), "{err}");
        let unknown = serde_json::from_str::<EnvKind>("\"test-never\"").expect_err("unknown");
        assert!(
            unknown.to_string().contains("unknown env \"test-never\""),
            "{unknown}"
        );
    }
}
