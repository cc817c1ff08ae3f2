//! MountainCarContinuous-v0 exactly as Gymnasium 1.4 computes it, numpy's precisions included.
//!
//! The state is `[position, velocity]`, the observation the same in float32; one action, the
//! force, in [−1, 1]. 999 steps at most; the episode terminates at the flag (`position ≥ 0.45`
//! with `velocity ≥ 0`); reward `−0.1·a²` a step (of the action as given, not the clipped one)
//! and +100 on reaching the flag; solved at 90. Reset: `position = uniform(−0.6, −0.4)`,
//! `velocity = 0`.
//!
//! Gymnasium holds the state in a float64 array after a reset and in a float32 array after a
//! step, and its `step` mixes numpy float32 and float64 scalars with Python floats, so the
//! precision of each operation depends on its operands (numpy 2's promotion, [`Num`]): the force
//! is the action's float32 unless the clip replaced it with a Python float, `force·0.0015 −
//! 0.0025·cos(3·position)` is float32 when the force is (the Python float is rounded to float32
//! first), the sums with the state are float32 after the first step and float64 on it, the clips
//! put Python floats in, and the comparisons are made in the precision of their operands.

use crate::action::BoxSpace;
use crate::seeding::Pcg64;
use crate::{ActionSpace, Dynamics, RewardBounds};

/// `[position, velocity]`, and whether Gymnasium holds them in float32 (after a step) or float64
/// (after a reset).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    values: [f64; 2],
    float32: bool,
}

impl AsRef<[f64]> for State {
    fn as_ref(&self) -> &[f64] {
        &self.values
    }
}

/// The state in float32.
pub type Obs = [f32; 2];
/// Observation length.
pub const OBS_DIM: usize = 2;

const MIN_ACTION: f64 = -1.0;
const MAX_ACTION: f64 = 1.0;
const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;
const GOAL_POSITION: f64 = 0.45;
const POWER: f64 = 0.0015;
const GRAVITY: f64 = 0.0025;

/// A number as Gymnasium's `step` holds it. numpy 2 (NEP 50): a Python float takes the type of
/// the numpy scalar it meets; float32 meeting float64 becomes float64; two Python floats stay one.
/// A comparison is made in the type the operands promote to.
#[derive(Debug, Clone, Copy)]
enum Num {
    F32(f32),
    F64(f64),
    /// A Python float (or int): float64, but weak.
    Py(f64),
}

impl Num {
    fn value(self) -> f64 {
        match self {
            Num::F32(v) => f64::from(v),
            Num::F64(v) | Num::Py(v) => v,
        }
    }

    /// `self ∘ other` in the precision numpy gives the pair.
    fn apply(self, other: Num, f32_op: fn(f32, f32) -> f32, f64_op: fn(f64, f64) -> f64) -> Num {
        match (self, other) {
            (Num::F64(_), _) | (_, Num::F64(_)) => Num::F64(f64_op(self.value(), other.value())),
            (Num::F32(a), Num::F32(b)) => Num::F32(f32_op(a, b)),
            (Num::F32(a), Num::Py(b)) => Num::F32(f32_op(a, b as f32)),
            (Num::Py(a), Num::F32(b)) => Num::F32(f32_op(a as f32, b)),
            (Num::Py(a), Num::Py(b)) => Num::Py(f64_op(a, b)),
        }
    }

    fn add(self, other: Num) -> Num {
        self.apply(other, |a, b| a + b, |a, b| a + b)
    }

    fn sub(self, other: Num) -> Num {
        self.apply(other, |a, b| a - b, |a, b| a - b)
    }

    fn mul(self, other: Num) -> Num {
        self.apply(other, |a, b| a * b, |a, b| a * b)
    }

    /// `self` and `other` in their common precision, for a comparison: IEEE comparisons then
    /// answer as Python's do, false for a NaN (a NaN action makes the state NaN; Gymnasium then
    /// runs to its time limit).
    fn promoted(self, other: Num) -> (f64, f64) {
        match (self, other) {
            (Num::F64(_), _) | (_, Num::F64(_)) | (Num::Py(_), Num::Py(_)) => {
                (self.value(), other.value())
            }
            // A float32 with a float32 or a Python float: both as float32.
            _ => (
                f64::from(self.value() as f32),
                f64::from(other.value() as f32),
            ),
        }
    }

    fn gt(self, other: Num) -> bool {
        let (a, b) = self.promoted(other);
        a > b
    }

    fn lt(self, other: Num) -> bool {
        let (a, b) = self.promoted(other);
        a < b
    }

    fn ge(self, other: Num) -> bool {
        let (a, b) = self.promoted(other);
        a >= b
    }

    fn eq(self, other: Num) -> bool {
        let (a, b) = self.promoted(other);
        a == b
    }
}

impl State {
    fn num(&self, i: usize) -> Num {
        if self.float32 {
            Num::F32(self.values[i] as f32)
        } else {
            Num::F64(self.values[i])
        }
    }
}

/// `min(max(a, −1.0), 1.0)` with Python's `max` and `min` (each keeps its first argument unless
/// the second is strictly beyond it): the action's float32, or the Python float of the bound it
/// crossed.
fn force(action: [f32; 1]) -> Num {
    let a = Num::F32(action[0]);
    let at_least_min = if Num::Py(MIN_ACTION).gt(a) {
        Num::Py(MIN_ACTION)
    } else {
        a
    };
    if Num::Py(MAX_ACTION).lt(at_least_min) {
        Num::Py(MAX_ACTION)
    } else {
        at_least_min
    }
}

/// MountainCarContinuous-v0.
#[derive(Debug, Clone, Copy)]
pub struct MountainCarContinuousV0;

impl Dynamics for MountainCarContinuousV0 {
    const ID: &'static str = "MountainCarContinuous-v0";
    const ACTIONS: ActionSpace = ActionSpace::Box(BoxSpace {
        low: &[MIN_ACTION as f32],
        high: &[MAX_ACTION as f32],
    });
    const OBS_DIM: usize = OBS_DIM;
    const MAX_EPISODE_STEPS: u32 = 999;
    const REWARD_THRESHOLD: Option<f64> = Some(90.0);
    // −0.1·a² with |a| ≤ 1 a step, and +100 on the one that reaches the flag.
    const REWARD_BOUNDS: RewardBounds = RewardBounds {
        step_low: -0.1,
        step_high: 0.0,
        end_low: 100.0 - 0.1,
        end_high: 100.0,
    };
    const OBS_BOUNDS: &'static [(f32, f32)] = &[
        (MIN_POSITION as f32, MAX_POSITION as f32),
        (-MAX_SPEED as f32, MAX_SPEED as f32),
    ];
    type Action = [f32; 1];
    type State = State;
    type Obs = Obs;

    /// A recorded state's precision is not in the record: it is taken as float32 when both
    /// values are float32 values (a reset's uniform position is one with probability 2⁻²⁹; the
    /// reference check would show such a misreading as a deviation, never hide one).
    fn state_from(values: &[f64]) -> Option<State> {
        let values: [f64; 2] = values.try_into().ok()?;
        let float32 = values.iter().all(|&v| f64::from(v as f32) == v);
        Some(State { values, float32 })
    }

    fn reset_state(rng: &mut Pcg64) -> State {
        State {
            values: [rng.uniform(-0.6, -0.4), 0.0],
            float32: false,
        }
    }

    fn step(s: &State, action: [f32; 1]) -> State {
        let (mut position, mut velocity) = (s.num(0), s.num(1));
        let gravity = Num::Py(GRAVITY * (position.mul(Num::Py(3.0)).value()).cos());
        velocity = velocity.add(force(action).mul(Num::Py(POWER)).sub(gravity));
        if velocity.gt(Num::Py(MAX_SPEED)) {
            velocity = Num::Py(MAX_SPEED);
        }
        if velocity.lt(Num::Py(-MAX_SPEED)) {
            velocity = Num::Py(-MAX_SPEED);
        }
        position = position.add(velocity);
        if position.gt(Num::Py(MAX_POSITION)) {
            position = Num::Py(MAX_POSITION);
        }
        if position.lt(Num::Py(MIN_POSITION)) {
            position = Num::Py(MIN_POSITION);
        }
        if position.eq(Num::Py(MIN_POSITION)) && velocity.lt(Num::Py(0.0)) {
            velocity = Num::Py(0.0);
        }
        // `np.array([position, velocity], dtype=np.float32)`.
        State {
            values: [
                f64::from(position.value() as f32),
                f64::from(velocity.value() as f32),
            ],
            float32: true,
        }
    }

    /// `position ≥ 0.45 and velocity ≥ 0`, compared as Gymnasium's step does: on the float32
    /// values it stores (a clipped Python float is far from the goal's edge).
    fn terminated(s: &State) -> bool {
        s.num(0).ge(Num::Py(GOAL_POSITION)) && s.num(1).ge(Num::Py(0.0))
    }

    /// `100` at the flag, minus `math.pow(a, 2)·0.1` of the action as given (Python floats).
    fn reward(_s: &State, action: [f32; 1], terminated: bool) -> f64 {
        let square = f64::from(action[0]).powf(std::hint::black_box(2.0));
        let base = if terminated { 100.0 } else { 0.0 };
        base - square * 0.1
    }

    fn observe(s: &State) -> Obs {
        [s.values[0] as f32, s.values[1] as f32]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn promotion_follows_numpy() {
        // float32 with a Python float: float32, the Python float rounded first.
        let sum = Num::F32(0.1).add(Num::Py(0.2));
        assert!(matches!(sum, Num::F32(v) if v == 0.1f32 + 0.2f32));
        // float32 with float64: float64.
        assert!(
            matches!(Num::F32(0.1).add(Num::F64(0.2)), Num::F64(v) if v == f64::from(0.1f32) + 0.2)
        );
        assert!(matches!(Num::Py(0.1).add(Num::Py(0.2)), Num::Py(v) if v == 0.1 + 0.2));
        // Compared in float32: float32's −1.2 equals the Python float −1.2 there.
        assert!(Num::F32(-1.2).eq(Num::Py(-1.2)));
        assert!(!Num::F64(f64::from(-1.2f32)).eq(Num::Py(-1.2)));
    }

    #[test]
    fn a_nan_action_runs_to_the_time_limit_as_in_gymnasium() {
        // Python: every comparison with NaN is false, so the clips and the goal test pass it by.
        let mut env = crate::Env::<MountainCarContinuousV0>::new(0);
        let first = env.step([f32::NAN]);
        assert!(first.obs.iter().all(|v| v.is_nan()) && !first.terminated);
        let steps = 1
            + (1..999)
                .map(|_| env.step([0.0]))
                .take_while(|s| !s.done())
                .count();
        assert_eq!(steps, 998, "only the time limit ends it");
    }

    #[test]
    fn the_force_is_the_action_or_the_bound_it_crossed() {
        assert!(matches!(force([0.5]), Num::F32(v) if v == 0.5));
        assert!(matches!(force([1.5]), Num::Py(v) if v == 1.0));
        assert!(matches!(force([-3.0]), Num::Py(v) if v == -1.0));
        assert!(matches!(force([1.0]), Num::F32(v) if v == 1.0));
    }
}
