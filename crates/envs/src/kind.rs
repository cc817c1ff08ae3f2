//! Which environment a run trains on, and that env's instances behind one type: what every layer
//! above this crate works through.
//!
//! [`EnvKind`] is the run's choice (`env = "acrobot"` in a config file, `--env acrobot`), with the
//! figures a learner and a validator need (observation width, action count, time limit, solved
//! threshold). [`EnvBatch`] holds a batch of one kind's envs, what actors step: dispatch is
//! static, one `match` on the kind per batch step, then the kind's own monomorphic loop over its
//! envs (a registered env's batch: one virtual call). [`SingleEnv`], one env for evaluation and
//! pictures, is boxed for every kind. [`Observation`] carries any shipped env's observation inline,
//! so the transitions above this crate stay `Copy` and heap-free.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::Dynamics;
use crate::acrobot::AcrobotV1;
use crate::action::{Action, ActionSpace, Actions, EnvAction};
use crate::batch::{Batch, FinishedEpisode};
use crate::cartpole::CartPoleV1;
use crate::dynamic::{DynBatch, DynEnv};
use crate::env::{Env, Step};
use crate::mountain_car::MountainCarV0;
use crate::mountain_car_continuous::MountainCarContinuousV0;
use crate::observation::{MAX_OBS_DIM, Observation};
use crate::pendulum::PendulumV1;
use crate::registry::{self, RegisteredId};

/// An env fulcrum trains on: a shipped one, or one this program registered
/// ([`registry::register`]). Config files and flags name it ([`EnvKind::name`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum EnvKind {
    /// CartPole-v1 (the chapter's inverted pendulum).
    #[default]
    CartPole,
    /// Acrobot-v1.
    Acrobot,
    /// MountainCar-v0.
    MountainCar,
    /// Pendulum-v1: the inverted pendulum swung up with a continuous torque.
    Pendulum,
    /// MountainCarContinuous-v0.
    MountainCarContinuous,
    /// An env this program registered.
    Registered(RegisteredId),
}

/// Runs `$body` with `$d` the [`Dynamics`] type of `$kind`, or `$registered` with `$spec` the
/// registered env's spec.
macro_rules! with_dynamics {
    ($kind:expr, $d:ident => $body:expr, $spec:ident => $registered:expr) => {
        match $kind {
            EnvKind::Registered(id) => {
                let $spec = registry::spec(id);
                $registered
            }
            EnvKind::CartPole => {
                type $d = CartPoleV1;
                $body
            }
            EnvKind::Acrobot => {
                type $d = AcrobotV1;
                $body
            }
            EnvKind::MountainCar => {
                type $d = MountainCarV0;
                $body
            }
            EnvKind::Pendulum => {
                type $d = PendulumV1;
                $body
            }
            EnvKind::MountainCarContinuous => {
                type $d = MountainCarContinuousV0;
                $body
            }
        }
    };
}

/// A name that is no env's, or a Gymnasium env (`gym:ID`) that cannot be made.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnknownEnv {
    /// The name given.
    pub name: String,
    /// Why a `gym:` env cannot be made (its worker's words).
    pub gym: Option<String>,
}

impl std::fmt::Display for UnknownEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.gym {
            Some(why) => write!(f, "env {:?}: {why}", self.name),
            None => write!(
                f,
                "unknown env {:?}: the envs are {}, or any Gymnasium env as gym:ID",
                self.name,
                EnvKind::names()
            ),
        }
    }
}

impl std::error::Error for UnknownEnv {}

impl EnvKind {
    /// Every env fulcrum ships, in the order help texts list them: the discrete ones, then the
    /// two whose actions are continuous.
    pub const ALL: [EnvKind; 5] = [
        EnvKind::CartPole,
        EnvKind::Acrobot,
        EnvKind::MountainCar,
        EnvKind::Pendulum,
        EnvKind::MountainCarContinuous,
    ];

    /// Every env of this program: the shipped ones, then the ones it registered.
    pub fn all() -> Vec<EnvKind> {
        let mut all = Self::ALL.to_vec();
        all.extend(registry::registered());
        all
    }

    /// The name config files and flags use (`cartpole`).
    pub fn name(self) -> &'static str {
        match self {
            EnvKind::CartPole => "cartpole",
            EnvKind::Acrobot => "acrobot",
            EnvKind::MountainCar => "mountaincar",
            EnvKind::Pendulum => "pendulum",
            EnvKind::MountainCarContinuous => "mountaincar-continuous",
            EnvKind::Registered(id) => registry::spec(id).name,
        }
    }

    /// Every env's name, comma-separated (for messages).
    pub fn names() -> String {
        Self::all()
            .into_iter()
            .map(Self::name)
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The env called `name` (its config name, or its Gymnasium id); `gym:ID` is Gymnasium's
    /// own env `ID` stepped in Python ([`crate::gym`]), registered the first time it is named.
    pub fn parse(name: &str) -> Result<Self, UnknownEnv> {
        if name.starts_with(crate::gym::PREFIX) {
            return registry::register_gym(name).map_err(|why| UnknownEnv {
                name: name.to_owned(),
                gym: Some(why),
            });
        }
        Self::all()
            .into_iter()
            .find(|k| k.name() == name || k.gym_id() == name)
            .ok_or_else(|| UnknownEnv {
                name: name.to_owned(),
                gym: None,
            })
    }

    /// Gymnasium's id (`CartPole-v1`).
    pub fn gym_id(self) -> &'static str {
        with_dynamics!(self, D => D::ID, spec => spec.gym_id)
    }

    /// Length of an observation.
    pub fn obs_dim(self) -> usize {
        with_dynamics!(self, D => D::OBS_DIM, spec => spec.obs_dim)
    }

    /// Gymnasium's observation space per component ([`Dynamics::OBS_BOUNDS`]; empty: none
    /// declared).
    pub fn obs_bounds(self) -> &'static [(f32, f32)] {
        with_dynamics!(self, D => D::OBS_BOUNDS, spec => spec.obs_bounds)
    }

    /// Gymnasium's action space of the env.
    pub fn action_space(self) -> ActionSpace {
        with_dynamics!(self, D => D::ACTIONS, spec => spec.action_space)
    }

    /// Discrete actions `0..n_actions()`; 0 for an env whose actions are a box (it has none).
    pub fn n_actions(self) -> usize {
        self.action_space().n_discrete()
    }

    /// The time limit: an episode is truncated after this many steps.
    pub fn max_episode_steps(self) -> u32 {
        with_dynamics!(self, D => D::MAX_EPISODE_STEPS, spec => spec.max_episode_steps)
    }

    /// The return at which Gymnasium calls the env solved (CartPole 475, Acrobot −100,
    /// MountainCar −110, MountainCarContinuous 90); `None` where Gymnasium names none
    /// (Pendulum-v1).
    pub fn reward_threshold(self) -> Option<f64> {
        with_dynamics!(self, D => D::REWARD_THRESHOLD, spec => spec.reward_threshold)
    }

    /// The lowest and highest return an episode can have (CartPole 1 to 500, Acrobot −500 to 0,
    /// MountainCar −200 to −1), from the env's rewards and time limit
    /// ([`crate::RewardBounds::return_range`]).
    pub fn return_range(self) -> (f32, f32) {
        with_dynamics!(
            self,
            D => D::REWARD_BOUNDS.return_range(D::MAX_EPISODE_STEPS),
            spec => spec.return_range
        )
    }

    /// A termination is the goal reached (Acrobot's tip over the line, MountainCar's flag), not a
    /// failure (CartPole's pole down). A registered env's termination means what its author made
    /// it; it is not counted as a goal here (a Gymnasium env's is its shipped twin's).
    pub fn terminates_at_goal(self) -> bool {
        matches!(
            self.shipped_twin().unwrap_or(self),
            EnvKind::Acrobot | EnvKind::MountainCar | EnvKind::MountainCarContinuous
        )
    }

    /// The shipped env a Gymnasium env (`gym:ID`) is — the same Gymnasium id, so the same
    /// dynamics step for step (`gym:CartPole-v1` is `cartpole`) — whose presets and meaning it
    /// takes; `None` for every other env (a registered Rust env's id is its own).
    pub fn shipped_twin(self) -> Option<EnvKind> {
        match self {
            EnvKind::Registered(id) if registry::spec(id).name.starts_with(crate::gym::PREFIX) => {
                let gym_id = registry::spec(id).gym_id;
                Self::ALL.into_iter().find(|k| k.gym_id() == gym_id)
            }
            _ => None,
        }
    }

    /// `n_envs` envs of this kind, env `i` reset with seed `seed + i`.
    pub fn batch(self, n_envs: usize, seed: u64) -> EnvBatch {
        match self {
            EnvKind::CartPole => EnvBatch::CartPole(Batch::new(n_envs, seed)),
            EnvKind::Acrobot => EnvBatch::Acrobot(Batch::new(n_envs, seed)),
            EnvKind::MountainCar => EnvBatch::MountainCar(Batch::new(n_envs, seed)),
            EnvKind::Pendulum => EnvBatch::Pendulum(Batch::new(n_envs, seed)),
            EnvKind::MountainCarContinuous => {
                EnvBatch::MountainCarContinuous(Batch::new(n_envs, seed))
            }
            EnvKind::Registered(id) => EnvBatch::Registered {
                kind: self,
                envs: (registry::spec(id).make_batch)(n_envs, seed),
            },
        }
    }

    /// One env of this kind, reset with `seed`.
    pub fn single(self, seed: u64) -> SingleEnv {
        let env: Box<dyn DynEnv> = with_dynamics!(
            self,
            D => Box::new(Env::<D>::new(seed)),
            spec => (spec.make_single)(seed)
        );
        SingleEnv { kind: self, env }
    }
}

impl std::fmt::Display for EnvKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Serialize for EnvKind {
    /// As its name.
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for EnvKind {
    /// From its name: an env this program has not (the message lists those it has).
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let name = String::deserialize(deserializer)?;
        Self::parse(&name).map_err(serde::de::Error::custom)
    }
}

impl std::str::FromStr for EnvKind {
    type Err = UnknownEnv;

    fn from_str(s: &str) -> Result<Self, UnknownEnv> {
        Self::parse(s)
    }
}

// Every shipped env's observation fits an `Observation` (a registered one is checked by
// `registry::register`).
const _: () = assert!(
    CartPoleV1::OBS_DIM <= MAX_OBS_DIM
        && AcrobotV1::OBS_DIM <= MAX_OBS_DIM
        && MountainCarV0::OBS_DIM <= MAX_OBS_DIM
        && PendulumV1::OBS_DIM <= MAX_OBS_DIM
        && MountainCarContinuousV0::OBS_DIM <= MAX_OBS_DIM
);

/// A batch of envs of one kind ([`Batch`] of its dynamics).
#[derive(Debug, Clone)]
pub enum EnvBatch {
    /// CartPole-v1.
    CartPole(Batch<CartPoleV1>),
    /// Acrobot-v1.
    Acrobot(Batch<AcrobotV1>),
    /// MountainCar-v0.
    MountainCar(Batch<MountainCarV0>),
    /// Pendulum-v1.
    Pendulum(Batch<PendulumV1>),
    /// MountainCarContinuous-v0.
    MountainCarContinuous(Batch<MountainCarContinuousV0>),
    /// A registered env.
    Registered {
        /// Which.
        kind: EnvKind,
        /// Its batch.
        envs: Box<dyn DynBatch>,
    },
}

/// Runs `$body` with `$b` the batch inside `$batch`.
macro_rules! each_batch {
    ($batch:expr, $b:ident => $body:expr) => {
        match $batch {
            EnvBatch::CartPole($b) => $body,
            EnvBatch::Acrobot($b) => $body,
            EnvBatch::MountainCar($b) => $body,
            EnvBatch::Pendulum($b) => $body,
            EnvBatch::MountainCarContinuous($b) => $body,
            EnvBatch::Registered { envs: $b, .. } => $body,
        }
    };
}

impl EnvBatch {
    /// The kind of env.
    pub fn kind(&self) -> EnvKind {
        match self {
            EnvBatch::CartPole(_) => EnvKind::CartPole,
            EnvBatch::Acrobot(_) => EnvKind::Acrobot,
            EnvBatch::MountainCar(_) => EnvKind::MountainCar,
            EnvBatch::Pendulum(_) => EnvKind::Pendulum,
            EnvBatch::MountainCarContinuous(_) => EnvKind::MountainCarContinuous,
            EnvBatch::Registered { kind, .. } => *kind,
        }
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        each_batch!(self, b => b.len())
    }

    /// True for a batch of zero envs.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// [`Batch::step`] with one action per env of the batch's space (another space's actions
    /// are a bug of the caller).
    #[inline]
    pub fn step(&mut self, actions: Actions<'_>) {
        let kind = self.kind();
        match self {
            EnvBatch::CartPole(b) => b.step(discrete(kind, actions)),
            EnvBatch::Acrobot(b) => b.step(discrete(kind, actions)),
            EnvBatch::MountainCar(b) => b.step(discrete(kind, actions)),
            EnvBatch::Registered { envs, .. } => envs.step(actions),
            EnvBatch::Pendulum(b) => b.step_each(|i| box_action(kind, actions, i)),
            EnvBatch::MountainCarContinuous(b) => b.step_each(|i| box_action(kind, actions, i)),
        }
    }

    /// [`Batch::obs`].
    pub fn obs(&self) -> &[f32] {
        each_batch!(self, b => b.obs())
    }

    /// [`Batch::final_obs`].
    pub fn final_obs(&self) -> &[f32] {
        each_batch!(self, b => b.final_obs())
    }

    /// [`Batch::rewards`].
    pub fn rewards(&self) -> &[f32] {
        each_batch!(self, b => b.rewards())
    }

    /// [`Batch::terminated`].
    pub fn terminated(&self) -> &[bool] {
        each_batch!(self, b => b.terminated())
    }

    /// [`Batch::truncated`].
    pub fn truncated(&self) -> &[bool] {
        each_batch!(self, b => b.truncated())
    }

    /// [`Batch::finished`].
    pub fn finished(&self) -> &[FinishedEpisode] {
        each_batch!(self, b => b.finished())
    }
}

/// A discrete env's batch `actions`.
fn discrete(kind: EnvKind, actions: Actions<'_>) -> &[u8] {
    match actions {
        Actions::Discrete(a) => a,
        Actions::Continuous(_) => panic!("{} takes discrete actions", kind.gym_id()),
    }
}

/// Env `i`'s action of a box env's batch `actions`.
fn box_action<A: EnvAction>(kind: EnvKind, actions: Actions<'_>, i: usize) -> A {
    A::of_batch(actions, i).unwrap_or_else(|| {
        panic!(
            "{} takes {} actions, one per env",
            kind.gym_id(),
            kind.action_space().describe()
        )
    })
}

/// One env of any kind, behind a box: evaluation and pictures play it one step at a time, each
/// after a forward pass of the network, so one virtual call a step buys every kind one path.
#[derive(Debug, Clone)]
pub struct SingleEnv {
    kind: EnvKind,
    env: Box<dyn DynEnv>,
}

impl SingleEnv {
    /// The kind of env.
    pub fn kind(&self) -> EnvKind {
        self.kind
    }

    /// [`Env::reset`]: as a new env of `seed` (without a new env's cost: a Gymnasium env keeps
    /// its Python worker).
    pub fn reset(&mut self, seed: u64) -> Observation {
        self.env.reset(seed)
    }

    /// [`Env::reset_unseeded`].
    pub fn reset_unseeded(&mut self) -> Observation {
        self.env.reset_unseeded()
    }

    /// [`Env::step`] with an action of the env's space (another space's is a bug of the
    /// caller).
    pub fn step(&mut self, action: Action) -> Step<Observation> {
        self.env.step(action)
    }

    /// [`Env::obs`].
    pub fn obs(&self) -> Observation {
        self.env.obs()
    }

    /// [`Env::state`], as its float64 components.
    pub fn state(&self) -> &[f64] {
        self.env.state()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_unknown_names_list_the_known_ones() {
        for kind in EnvKind::ALL {
            assert_eq!(EnvKind::parse(kind.name()), Ok(kind));
            assert_eq!(EnvKind::parse(kind.gym_id()), Ok(kind));
            assert_eq!(kind.batch(2, 0).kind(), kind);
            assert_eq!(kind.single(0).kind(), kind);
            assert_eq!(kind.batch(2, 0).obs().len(), 2 * kind.obs_dim());
        }
        let err = EnvKind::parse("lunarlander")
            .expect_err("no such env")
            .to_string();
        // (Tests of the registry may have added envs of their own after these.)
        assert!(
            err.starts_with(
                "unknown env \"lunarlander\": the envs are cartpole, acrobot, mountaincar, pendulum, mountaincar-continuous"
            ),
            "{err}"
        );
    }

    /// An action of `kind`'s space chosen by `pick`: an index, or one of five points of the box
    /// from its low bound to its high one.
    fn action_of(kind: EnvKind, pick: u64) -> Action {
        match kind.action_space() {
            ActionSpace::Discrete(n) => Action::Discrete((pick % n as u64) as u8),
            ActionSpace::Box(b) => {
                let at = (pick % 5) as f32 / 4.0;
                let values: Vec<f32> = (0..b.dim())
                    .map(|k| b.low[k] + at * (b.high[k] - b.low[k]))
                    .collect();
                Action::Continuous(crate::Continuous::new(&values))
            }
        }
    }

    /// A batch's actions, one per pick.
    enum BatchActions {
        Discrete(Vec<u8>),
        Continuous(Vec<f32>),
    }

    impl BatchActions {
        fn of(kind: EnvKind, picks: &[u64]) -> Self {
            let actions = picks.iter().map(|&p| action_of(kind, p));
            match kind.action_space() {
                ActionSpace::Discrete(_) => BatchActions::Discrete(
                    actions
                        .map(|a| match a {
                            Action::Discrete(i) => i,
                            Action::Continuous(_) => unreachable!("a discrete space's action"),
                        })
                        .collect(),
                ),
                ActionSpace::Box(_) => BatchActions::Continuous(
                    actions
                        .flat_map(|a| match a {
                            Action::Continuous(c) => c.to_vec(),
                            Action::Discrete(_) => unreachable!("a box space's action"),
                        })
                        .collect(),
                ),
            }
        }

        fn as_actions(&self) -> Actions<'_> {
            match self {
                BatchActions::Discrete(a) => Actions::Discrete(a),
                BatchActions::Continuous(a) => Actions::Continuous(a),
            }
        }
    }

    #[test]
    fn return_ranges_follow_from_the_rewards_and_the_time_limit() {
        assert_eq!(EnvKind::CartPole.return_range(), (1.0, 500.0));
        assert_eq!(EnvKind::Acrobot.return_range(), (-500.0, 0.0));
        assert_eq!(EnvKind::MountainCar.return_range(), (-200.0, -1.0));
        let (lo, hi) = EnvKind::Pendulum.return_range();
        assert!((-3254.8..-3254.7).contains(&lo) && hi == 0.0, "{lo} {hi}");
        assert_eq!(
            EnvKind::MountainCarContinuous.return_range(),
            (-99.9, 100.0)
        );
        // And episodes played at random stay inside them.
        for kind in EnvKind::ALL {
            let (lo, hi) = kind.return_range();
            let mut env = kind.single(11);
            for episode in 0..20u32 {
                env.reset_unseeded();
                let mut total = 0.0;
                for t in 0..kind.max_episode_steps() {
                    let step = env.step(action_of(kind, u64::from(t + episode)));
                    total += step.reward;
                    if step.done() {
                        break;
                    }
                }
                assert!((lo..=hi).contains(&total), "{kind}: {total}");
            }
        }
    }

    #[test]
    fn observations_stay_inside_the_declared_bounds() {
        // Gymnasium's observation spaces as float32 (CartPole's velocities unbounded).
        assert_eq!(EnvKind::CartPole.obs_bounds()[0], (-4.8, 4.8));
        assert_eq!(EnvKind::CartPole.obs_bounds()[2].1, 0.418_879_03);
        assert_eq!(
            EnvKind::MountainCar.obs_bounds(),
            &[(-1.2, 0.6), (-0.07, 0.07)]
        );
        assert_eq!(EnvKind::Acrobot.obs_bounds()[5].1, 28.274_334);
        for kind in EnvKind::ALL {
            let bounds = kind.obs_bounds();
            assert_eq!(bounds.len(), kind.obs_dim(), "{kind}");
            let mut batch = kind.batch(4, 3);
            let mut rng = crate::seeding::Pcg64::from_seed(9);
            for _ in 0..5_000 {
                let picks: Vec<u64> = (0..4).map(|_| rng.next_u64()).collect();
                batch.step(BatchActions::of(kind, &picks).as_actions());
                for obs in [batch.obs(), batch.final_obs()] {
                    for (k, &x) in obs.iter().enumerate() {
                        let (low, high) = bounds[k % kind.obs_dim()];
                        assert!((low..=high).contains(&x), "{kind} component {k}: {x}");
                    }
                }
            }
        }
    }

    #[test]
    fn observations_compare_and_deref_as_their_values() {
        let a = Observation::from([1.0, 2.0]);
        assert_eq!(&*a, &[1.0, 2.0]);
        assert_eq!(a, Observation::new(&[1.0, 2.0]));
        assert_ne!(a, Observation::from([1.0, 2.0, 0.0]));
        assert_eq!(format!("{a:?}"), "[1.0, 2.0]");
    }

    #[test]
    fn a_single_env_steps_as_its_dynamics() {
        for kind in EnvKind::ALL {
            let mut env = kind.single(5);
            let mut batch = kind.batch(1, 5);
            assert_eq!(&*env.obs(), batch.obs());
            for t in 0..50u64 {
                let step = env.step(action_of(kind, t));
                batch.step(BatchActions::of(kind, &[t]).as_actions());
                assert_eq!(&*step.obs, batch.final_obs(), "{kind} step {t}");
                assert_eq!(step.reward, batch.rewards()[0]);
                if step.done() {
                    break;
                }
            }
        }
    }
}
