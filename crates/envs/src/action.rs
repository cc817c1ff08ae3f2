//! What an env's actions are: Gymnasium's `Discrete(n)` or `Box(low, high)` space, one action of
//! each, and the bounds of the rewards a step can give.

/// Gymnasium's action space of an env.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActionSpace {
    /// Actions `0..n`.
    Discrete(usize),
    /// Vectors of float32 within per-component bounds.
    Box(BoxSpace),
}

/// A `Box` action space: `low[i] ≤ a[i] ≤ high[i]`, as float32.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxSpace {
    /// Each component's lowest value.
    pub low: &'static [f32],
    /// Each component's highest value.
    pub high: &'static [f32],
}

impl BoxSpace {
    /// A space fulcrum can act in: 1 to [`MAX_ACTION_DIM`] components, each with finite bounds
    /// `low < high` (the policies scale to them); the message says what is not.
    pub fn check(&self) -> Result<(), String> {
        if !(1..=MAX_ACTION_DIM).contains(&self.dim()) || self.low.len() != self.high.len() {
            return Err(format!(
                "a Box action space of {} components (1 to {MAX_ACTION_DIM} fit)",
                self.dim()
            ));
        }
        let bounded = self
            .low
            .iter()
            .zip(self.high)
            .all(|(l, h)| l.is_finite() && h.is_finite() && l < h);
        if !bounded {
            return Err(format!(
                "a Box action space with bounds {:?} to {:?} (each component needs finite bounds, low < high)",
                self.low, self.high
            ));
        }
        Ok(())
    }

    /// Components of an action.
    pub const fn dim(&self) -> usize {
        self.low.len()
    }

    /// `action` has this space's width, and every component is finite and inside its bounds.
    pub fn contains(&self, action: &[f32]) -> bool {
        action.len() == self.dim()
            && action
                .iter()
                .zip(self.low.iter().zip(self.high))
                .all(|(a, (low, high))| a.is_finite() && low <= a && a <= high)
    }
}

impl ActionSpace {
    /// The number of discrete actions: a box space has none (0).
    pub const fn n_discrete(&self) -> usize {
        match self {
            ActionSpace::Discrete(n) => *n,
            ActionSpace::Box(_) => 0,
        }
    }

    /// Gymnasium's way of writing it (`Discrete(2)`, `Box(-2.0, 2.0, (1,))`), for messages.
    pub fn describe(&self) -> String {
        match self {
            ActionSpace::Discrete(n) => format!("Discrete({n})"),
            ActionSpace::Box(b)
                if !b.low.is_empty()
                    && b.low.iter().all(|&l| l == b.low[0])
                    && b.high.iter().all(|&h| h == b.high[0]) =>
            {
                format!("Box({:?}, {:?}, ({},))", b.low[0], b.high[0], b.dim())
            }
            ActionSpace::Box(b) => format!("Box({:?}, {:?}, ({},))", b.low, b.high, b.dim()),
        }
    }
}

/// An action as a reference file records it: a discrete action's number, a box action's list of
/// float32 values written as float64.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Recorded<'a> {
    /// A number.
    Number(f64),
    /// A list of numbers.
    List(&'a [f64]),
}

/// The most components a box action has among the envs here (Pendulum-v1 and
/// MountainCarContinuous-v0 have one).
pub const MAX_ACTION_DIM: usize = 4;

/// One action of any env, inline (what transitions carry, what a [`crate::SingleEnv`] takes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// A discrete action's index.
    Discrete(u8),
    /// A box action's components.
    Continuous(Continuous),
}

/// A box action's components, inline (at most [`MAX_ACTION_DIM`]); it derefs to them.
#[derive(Clone, Copy)]
pub struct Continuous {
    len: u8,
    values: [f32; MAX_ACTION_DIM],
}

impl Continuous {
    /// The action `values` (at most [`MAX_ACTION_DIM`]: more is a bug of the caller).
    pub fn new(values: &[f32]) -> Self {
        assert!(
            values.len() <= MAX_ACTION_DIM,
            "an action of {} components is wider than {MAX_ACTION_DIM}",
            values.len()
        );
        let mut inline = [0.0; MAX_ACTION_DIM];
        inline[..values.len()].copy_from_slice(values);
        Self {
            len: values.len() as u8,
            values: inline,
        }
    }
}

impl std::ops::Deref for Continuous {
    type Target = [f32];

    fn deref(&self) -> &[f32] {
        &self.values[..usize::from(self.len)]
    }
}

impl PartialEq for Continuous {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl std::fmt::Debug for Continuous {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        (**self).fmt(f)
    }
}

/// A batch's actions, one per env: discrete indices, or box components (`dim` per env,
/// env-major).
#[derive(Debug, Clone, Copy)]
pub enum Actions<'a> {
    /// One index per env.
    Discrete(&'a [u8]),
    /// `dim` components per env.
    Continuous(&'a [f32]),
}

/// One action of an env, as [`crate::Dynamics::Action`]: how a reference file's recorded action,
/// an [`Action`] and a batch's [`Actions`] become one.
pub trait EnvAction: Copy + PartialEq + std::fmt::Debug + Send + Sync + 'static {
    /// The action `recorded`, or `None` when it is not one of `space`'s actions' shape (a box
    /// action may lie outside the bounds: the env clips it).
    fn from_recorded(recorded: Recorded<'_>, space: &ActionSpace) -> Option<Self>;
    /// `action` as this env's, or `None` when it is another space's.
    fn from_action(action: &Action) -> Option<Self>;
    /// Env `i`'s action of `actions`, or `None` when they are another space's (or too few).
    fn of_batch(actions: Actions<'_>, i: usize) -> Option<Self>;
}

impl EnvAction for u8 {
    fn from_action(action: &Action) -> Option<Self> {
        match action {
            Action::Discrete(a) => Some(*a),
            Action::Continuous(_) => None,
        }
    }

    fn of_batch(actions: Actions<'_>, i: usize) -> Option<Self> {
        match actions {
            Actions::Discrete(a) => a.get(i).copied(),
            Actions::Continuous(_) => None,
        }
    }

    fn from_recorded(recorded: Recorded<'_>, space: &ActionSpace) -> Option<Self> {
        let (Recorded::Number(value), ActionSpace::Discrete(n)) = (recorded, space) else {
            return None;
        };
        (value >= 0.0 && value < *n as f64 && value.fract() == 0.0).then_some(value as u8)
    }
}

impl<const N: usize> EnvAction for [f32; N] {
    fn from_action(action: &Action) -> Option<Self> {
        match action {
            Action::Continuous(values) => (**values).try_into().ok(),
            Action::Discrete(_) => None,
        }
    }

    fn of_batch(actions: Actions<'_>, i: usize) -> Option<Self> {
        match actions {
            Actions::Continuous(values) => values.get(i * N..(i + 1) * N)?.try_into().ok(),
            Actions::Discrete(_) => None,
        }
    }

    fn from_recorded(recorded: Recorded<'_>, space: &ActionSpace) -> Option<Self> {
        let (Recorded::List(values), ActionSpace::Box(space)) = (recorded, space) else {
            return None;
        };
        if values.len() != N || space.dim() != N {
            return None;
        }
        let action: [f32; N] = std::array::from_fn(|i| values[i] as f32);
        // A float32 written as float64 reads back exactly; anything else is not a float32.
        action
            .iter()
            .zip(values)
            .all(|(&a, &v)| f64::from(a).to_bits() == v.to_bits())
            .then_some(action)
    }
}

/// The rewards one step can give: of a step that does not end the episode by terminating, and
/// of the one that does (for an env that never terminates, the same as a step's). Within an
/// env's action bounds; what an episode's return can be follows from them and the time limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardBounds {
    /// The lowest reward of a step that does not terminate.
    pub step_low: f64,
    /// The highest.
    pub step_high: f64,
    /// The lowest reward of the terminating step.
    pub end_low: f64,
    /// The highest.
    pub end_high: f64,
}

impl RewardBounds {
    /// Every step gives `step`, the terminating one `end`.
    pub const fn constant(step: f64, end: f64) -> Self {
        Self {
            step_low: step,
            step_high: step,
            end_low: end,
            end_high: end,
        }
    }

    /// The lowest and highest return of an episode of at most `limit` steps: one of `L` steps
    /// returns between `(L − 1)·step_low + end_low` and `(L − 1)·step_high + end_high` when it
    /// terminates and between `limit·step_low` and `limit·step_high` when the time limit
    /// truncates it. Both are linear in `L`, so the extremes are among three episodes:
    /// terminated at once, terminated at the limit, truncated.
    pub fn return_range(&self, limit: u32) -> (f32, f32) {
        let limit = f64::from(limit);
        let lows = [
            self.end_low,
            (limit - 1.0) * self.step_low + self.end_low,
            limit * self.step_low,
        ];
        let highs = [
            self.end_high,
            (limit - 1.0) * self.step_high + self.end_high,
            limit * self.step_high,
        ];
        let lo = lows.into_iter().fold(f64::INFINITY, f64::min);
        let hi = highs.into_iter().fold(f64::NEG_INFINITY, f64::max);
        (lo as f32, hi as f32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TORQUE: BoxSpace = BoxSpace {
        low: &[-2.0],
        high: &[2.0],
    };

    #[test]
    fn recorded_actions_are_read_only_in_their_spaces_shape() {
        use Recorded::{List, Number};
        let discrete = ActionSpace::Discrete(3);
        assert_eq!(u8::from_recorded(Number(2.0), &discrete), Some(2));
        for bad in [Number(3.0), Number(-1.0), Number(0.5), List(&[1.0])] {
            assert_eq!(u8::from_recorded(bad, &discrete), None, "{bad:?}");
        }
        let torque = ActionSpace::Box(TORQUE);
        // Outside the bounds is an action (the env clips it); not a float32 is not.
        let read = |r| <[f32; 1]>::from_recorded(r, &torque);
        assert_eq!(read(List(&[-2.5])), Some([-2.5f32]));
        for bad in [List(&[0.1]), List(&[1.0, 1.0]), List(&[]), Number(1.0)] {
            assert_eq!(read(bad), None, "{bad:?}");
        }
        assert_eq!(<[f32; 1]>::from_recorded(List(&[1.0]), &discrete), None);
    }

    #[test]
    fn a_box_contains_finite_actions_within_its_bounds() {
        assert!(TORQUE.contains(&[2.0]) && TORQUE.contains(&[-2.0]) && TORQUE.contains(&[-0.0]));
        for bad in [
            &[2.0001][..],
            &[f32::NAN],
            &[f32::INFINITY],
            &[0.0, 0.0],
            &[],
        ] {
            assert!(!TORQUE.contains(bad), "{bad:?}");
        }
    }

    #[test]
    fn return_ranges_of_the_reward_shapes() {
        // CartPole: 1 a step, terminating or not: 1 (falls at once) to 500.
        assert_eq!(
            RewardBounds::constant(1.0, 1.0).return_range(500),
            (1.0, 500.0)
        );
        // Acrobot: −1 a step, 0 on the terminating one.
        assert_eq!(
            RewardBounds::constant(-1.0, 0.0).return_range(500),
            (-500.0, 0.0)
        );
        // A never-terminating env's end is its step: the truncated episode's bounds.
        let pendulum = RewardBounds {
            step_low: -16.0,
            step_high: 0.0,
            end_low: -16.0,
            end_high: 0.0,
        };
        assert_eq!(pendulum.return_range(200), (-3200.0, 0.0));
    }
}
