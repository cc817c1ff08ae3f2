//! Envs a program registers by name: a user's own [`Dynamics`], trained like a shipped env, and
//! the Gymnasium envs a run names (`gym:ID`, [`crate::gym`]).
//!
//! `register::<MyEnv>("my-env")` before `cli::main()` makes `--env my-env` and `env = "my-env"`
//! mean `MyEnv` in that program and in every role it spawns (they are the same program); a
//! `gym:ID` name registers itself the first time this process parses it, once its Python worker
//! has described the env. A registered env's envs run behind a box: one virtual call per batch
//! step, for those envs only (the shipped ones keep their static dispatch).

use std::sync::RwLock;

use crate::batch::Batch;
use crate::dynamic::{DynBatch, DynEnv};
use crate::env::Env;
use crate::kind::EnvKind;
use crate::observation::MAX_OBS_DIM;
use crate::{ActionSpace, Dynamics};

/// Which registered env (an index into this program's registry).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RegisteredId(u16);

/// What the registry knows of an env.
pub(crate) struct Spec {
    pub(crate) name: &'static str,
    pub(crate) gym_id: &'static str,
    pub(crate) obs_dim: usize,
    pub(crate) obs_bounds: &'static [(f32, f32)],
    pub(crate) action_space: ActionSpace,
    pub(crate) max_episode_steps: u32,
    /// A Rust env's always; a Gymnasium env's where its registration names one.
    pub(crate) reward_threshold: Option<f64>,
    pub(crate) return_range: (f32, f32),
    pub(crate) make_batch: Box<dyn Fn(usize, u64) -> Box<dyn DynBatch> + Send + Sync>,
    pub(crate) make_single: Box<dyn Fn(u64) -> Box<dyn DynEnv> + Send + Sync>,
}

impl std::fmt::Debug for Spec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Spec")
            .field("name", &self.name)
            .field("gym_id", &self.gym_id)
            .field("obs_dim", &self.obs_dim)
            .field("action_space", &self.action_space)
            .field("max_episode_steps", &self.max_episode_steps)
            .field("reward_threshold", &self.reward_threshold)
            .finish_non_exhaustive()
    }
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

fn make_batch<D: Dynamics>(n_envs: usize, seed: u64) -> Box<dyn DynBatch> {
    Box::new(Batch::<D>::new(n_envs, seed))
}

fn make_single<D: Dynamics>(seed: u64) -> Box<dyn DynEnv> {
    Box::new(Env::<D>::new(seed))
}

/// Registers `D` as the env called `name`, for this process: from now on `EnvKind::parse(name)`
/// is it, and config files and flags may name it. Refused: a name that is not 1 to 32 characters
/// of `[a-z0-9-]` or is another env's (or Gymnasium id), an observation wider than
/// [`MAX_OBS_DIM`], an action space that is neither `Discrete(1..=255)` nor a `Box` of at most
/// `MAX_ACTION_DIM` finite components, no time limit, no threshold or one that is not finite (the
/// solved test and `--until-solved` read it).
pub fn register<D: Dynamics>(name: &str) -> Result<EnvKind, RegisterError> {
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
    match D::ACTIONS {
        ActionSpace::Discrete(n) if (1..=255).contains(&n) => {}
        ActionSpace::Discrete(n) => {
            return Err(constants(format!(
                "{n} actions (1 to 255: an action is a byte)"
            )));
        }
        ActionSpace::Box(b) => b.check().map_err(constants)?,
    }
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
        action_space: D::ACTIONS,
        max_episode_steps: D::MAX_EPISODE_STEPS,
        reward_threshold: Some(reward_threshold),
        return_range: D::REWARD_BOUNDS.return_range(D::MAX_EPISODE_STEPS),
        make_batch: Box::new(make_batch::<D>),
        make_single: Box::new(make_single::<D>),
    }));
    registry.push(spec);
    Ok(EnvKind::Registered(RegisteredId(
        (registry.len() - 1) as u16,
    )))
}

/// The Gymnasium env `name` (`gym:ID`), registered in this process once its worker has described
/// it (a second call finds it); the message names what is missing (the interpreter, Gymnasium,
/// the user's module, an extra the env needs, a space fulcrum does not take).
pub(crate) fn register_gym(name: &str) -> Result<EnvKind, String> {
    let Some(id) = name
        .strip_prefix(crate::gym::PREFIX)
        .filter(|id| !id.is_empty())
    else {
        return Err(format!("{name:?} names no Gymnasium env (write gym:ID)"));
    };
    // Probed outside the lock: Python takes a while to start.
    if let Some(kind) = find(name) {
        return Ok(kind);
    }
    let probed = crate::gym::probe(id)?;
    let mut registry = REGISTRY.write().unwrap_or_else(|e| e.into_inner());
    if let Some(i) = registry.iter().position(|s| s.name == name) {
        return Ok(EnvKind::Registered(RegisteredId(i as u16)));
    }
    if registry.len() >= MAX_REGISTERED {
        return Err(RegisterError::Full.to_string());
    }
    let bounds: Vec<(f32, f32)> = probed
        .obs_low
        .iter()
        .zip(&probed.obs_high)
        .map(|(&low, &high)| {
            (
                low.map_or(f32::NEG_INFINITY, |l| l as f32),
                high.map_or(f32::INFINITY, |h| h as f32),
            )
        })
        .collect();
    let owned_id: &'static str = Box::leak(id.to_owned().into_boxed_str());
    let spec: &'static Spec = Box::leak(Box::new(Spec {
        name: Box::leak(name.to_owned().into_boxed_str()),
        gym_id: Box::leak(
            probed
                .id
                .clone()
                .unwrap_or_else(|| id.to_owned())
                .into_boxed_str(),
        ),
        obs_dim: probed.obs_dim,
        obs_bounds: Box::leak(bounds.into_boxed_slice()),
        action_space: probed.action_space(),
        max_episode_steps: probed.max_episode_steps.unwrap_or(u32::MAX),
        reward_threshold: probed.reward_threshold.filter(|t| t.is_finite()),
        // A Python env's rewards are its own: any finite return.
        return_range: (f32::MIN, f32::MAX),
        make_batch: Box::new(move |n, seed| {
            Box::new(crate::gym::GymBatch::new(owned_id, n, seed)) as Box<dyn DynBatch>
        }),
        make_single: Box::new(move |seed| {
            Box::new(crate::gym::GymEnv::new(owned_id, seed)) as Box<dyn DynEnv>
        }),
    }));
    registry.push(spec);
    Ok(EnvKind::Registered(RegisteredId(
        (registry.len() - 1) as u16,
    )))
}

/// The registered env called `name`, if there is one.
fn find(name: &str) -> Option<EnvKind> {
    let registry = REGISTRY.read().unwrap_or_else(|e| e.into_inner());
    registry
        .iter()
        .position(|s| s.name == name)
        .map(|i| EnvKind::Registered(RegisteredId(i as u16)))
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::Observation;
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

    /// A push on a line: the action a force in [−1, 1] (a box of one component), clipped as a
    /// Gymnasium env would; `WIDE` declares an unbounded box, which fulcrum cannot scale to.
    #[derive(Debug, Clone, Copy)]
    struct Push<const WIDE: bool>;

    impl<const WIDE: bool> Dynamics for Push<WIDE> {
        const ID: &'static str = if WIDE { "Push-v1" } else { "Push-v0" };
        const ACTIONS: ActionSpace = ActionSpace::Box(crate::BoxSpace {
            low: if WIDE { &[f32::NEG_INFINITY] } else { &[-1.0] },
            high: if WIDE { &[f32::INFINITY] } else { &[1.0] },
        });
        const OBS_DIM: usize = 1;
        const MAX_EPISODE_STEPS: u32 = 10;
        const REWARD_THRESHOLD: Option<f64> = Some(0.0);
        const REWARD_BOUNDS: crate::RewardBounds = crate::RewardBounds::constant(-1.0, 0.0);
        type Action = [f32; 1];
        type State = [f64; 1];
        type Obs = [f32; 1];

        fn state_from(values: &[f64]) -> Option<[f64; 1]> {
            values.try_into().ok()
        }
        fn reset_state(_: &mut Pcg64) -> [f64; 1] {
            [0.0]
        }
        fn step(s: &[f64; 1], action: [f32; 1]) -> [f64; 1] {
            [s[0] + f64::from(action[0].clamp(-1.0, 1.0))]
        }
        fn terminated(_: &[f64; 1]) -> bool {
            false
        }
        fn reward(s: &[f64; 1], _: [f32; 1], _: bool) -> f64 {
            -s[0].abs().min(1.0)
        }
        fn observe(s: &[f64; 1]) -> [f32; 1] {
            [s[0] as f32]
        }
    }

    #[test]
    fn a_registered_env_may_act_in_a_box() {
        let kind = register::<Push<false>>("test-push").expect("registered");
        assert!(matches!(kind.action_space(), ActionSpace::Box(b) if b.dim() == 1));
        let mut batch = kind.batch(2, 0);
        // The second push is clipped to 1, as the env's dynamics say.
        batch.step(crate::Actions::Continuous(&[0.5, 3.0]));
        assert_eq!(batch.obs(), &[0.5, 1.0]);
        let mut env = kind.single(0);
        assert_eq!(
            env.step(crate::Action::Continuous(crate::Continuous::new(&[-0.25])))
                .obs,
            Observation::from([-0.25])
        );
        let err = register::<Push<true>>("test-push-wide").expect_err("unbounded");
        assert!(err.to_string().contains("finite bounds"), "{err}");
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
