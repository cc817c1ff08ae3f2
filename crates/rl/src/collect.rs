//! What a policy actor sends: a rollout of a fixed number of steps (A2C, A3C) or whole episodes
//! (REINFORCE), collected from a [`PgActor`]'s batch of envs. The local trainer and the
//! distributed actors collect through the same functions.

use crate::actor::PgActor;
use crate::pg::Episode;
use crate::transition::{EpisodeStats, Rollout, Transition};

/// Collects one rollout: `rollout_len` steps of every env, or (0) until every env ended an episode.
pub fn collect_rollout<P: PgActor>(
    actor: &mut P,
    actor_idx: usize,
    rollout_len: usize,
    finished: &mut Vec<EpisodeStats>,
) -> Rollout<P::Action> {
    let mut transitions = Vec::with_capacity(rollout_len * actor.n_envs());
    if rollout_len > 0 {
        for _ in 0..rollout_len {
            actor.step(&mut transitions, finished);
        }
    } else {
        let n_envs = actor.n_envs();
        let mut ended = vec![false; n_envs];
        let start = finished.len();
        while !ended.iter().all(|&e| e) {
            actor.step(&mut transitions, finished);
            for s in &finished[start..] {
                ended[s.env_idx] = true;
            }
        }
    }
    Rollout {
        actor_idx,
        params_version: actor.params_version(),
        n_envs: actor.n_envs(),
        transitions,
    }
}

/// Cuts a stream of batch steps into complete episodes, per env.
#[derive(Debug, Clone)]
pub struct EpisodeCollector<A = u8> {
    in_progress: Vec<Vec<Transition<A>>>,
}

impl<A: Copy> EpisodeCollector<A> {
    /// For an actor with `n_envs` envs.
    pub fn new(n_envs: usize) -> Self {
        Self {
            in_progress: vec![Vec::new(); n_envs],
        }
    }

    /// Takes one batch step (`n_envs` transitions, env order); appends completed episodes.
    pub fn push_step(&mut self, step: &[Transition<A>], completed: &mut Vec<Episode<A>>) {
        for (buffer, t) in self.in_progress.iter_mut().zip(step) {
            buffer.push(*t);
            if t.episode_end {
                completed.push(std::mem::take(buffer));
            }
        }
    }
}

/// Runs `actor` until `collector` has produced `n_episodes` complete episodes.
pub fn collect_episodes<P: PgActor>(
    actor: &mut P,
    collector: &mut EpisodeCollector<P::Action>,
    n_episodes: usize,
    finished: &mut Vec<EpisodeStats>,
) -> Vec<Episode<P::Action>> {
    let mut completed = Vec::new();
    let mut step = Vec::with_capacity(actor.n_envs());
    while completed.len() < n_episodes {
        step.clear();
        actor.step(&mut step, finished);
        collector.push_step(&step, &mut completed);
    }
    completed
}
