//! One observation of any env, inline: what transitions above this crate carry, `Copy` and
//! heap-free.

use std::ops::Deref;

/// The widest observation an [`Observation`] holds: every shipped env fits (CartPole 4, Acrobot
/// 6, MountainCar 2), and so would LunarLander's 8.
pub const MAX_OBS_DIM: usize = 8;

/// One observation of any env, inline (at most [`MAX_OBS_DIM`] values); it derefs to its values.
#[derive(Clone, Copy)]
pub struct Observation {
    len: u8,
    values: [f32; MAX_OBS_DIM],
}

impl Observation {
    /// The observation `values` (at most [`MAX_OBS_DIM`] of them: longer is a bug of the caller).
    #[inline]
    pub fn new(values: &[f32]) -> Self {
        let mut inline = [0.0; MAX_OBS_DIM];
        copy_prefix(&mut inline, values);
        Self {
            len: values.len() as u8,
            values: inline,
        }
    }

    /// The values followed by zeros, [`MAX_OBS_DIM`] in all (the lanes of a wire record).
    pub fn padded(&self) -> &[f32; MAX_OBS_DIM] {
        &self.values
    }
}

/// `dst[..src.len()] = src`, as copies of a length known at compile time: an actor makes two
/// observations per env step, and a copy of a length known only at run time is a call to
/// `memcpy` that cost batched actors a fifth of their throughput (`fulcrum bench scaling`).
#[inline]
fn copy_prefix(dst: &mut [f32; MAX_OBS_DIM], src: &[f32]) {
    macro_rules! fixed {
        ($($n:literal)*) => {
            match src.len() {
                $($n => dst[..$n].copy_from_slice(&src[..$n]),)*
                n => panic!("an observation of {n} values is wider than {MAX_OBS_DIM}"),
            }
        };
    }
    fixed!(0 1 2 3 4 5 6 7 8);
}

impl Default for Observation {
    /// The empty observation.
    fn default() -> Self {
        Self::new(&[])
    }
}

impl Deref for Observation {
    type Target = [f32];

    fn deref(&self) -> &[f32] {
        &self.values[..usize::from(self.len)]
    }
}

impl PartialEq for Observation {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl std::fmt::Debug for Observation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        (**self).fmt(f)
    }
}

impl AsRef<[f32]> for Observation {
    fn as_ref(&self) -> &[f32] {
        self
    }
}

impl<const N: usize> From<[f32; N]> for Observation {
    fn from(values: [f32; N]) -> Self {
        Self::new(&values)
    }
}
