//! Hindsight experience replay (Andrychowicz et al. 2017) with the
//! `future` strategy: whole episodes are stored, and a sampled transition
//! `(s_t, a_t, s_{t+1})` keeps its episode's goal with probability
//! `1 / (k + 1)`; otherwise its goal becomes a pose the object reached
//! later in the same episode (uniform over steps `t + 1 … T`), and its
//! reward is recomputed for that goal.

use super::env::{ACTIONS, OBS, observe, reward};
use crate::executor::Executor;
use crate::geometry::Pose;
use crate::sim::Workspace;
use nalgebra::Point2;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;

/// One stored episode: `T` actions and the `T + 1` states around them.
#[derive(Debug, Clone, PartialEq)]
pub struct HerEpisode {
    pub goal: Pose,
    /// Measured poses of {B}, `T + 1`.
    pub poses: Vec<Pose>,
    /// Pusher centres in {W}, `T + 1`.
    pub pushers: Vec<Point2<f64>>,
    /// The actions taken (with exploration), `T`.
    pub actions: Vec<[f32; ACTIONS]>,
    /// The last step pushed the object out of the workspace: that
    /// transition is terminal (its value is the failure's, see
    /// [`Batch::terminal`]).
    pub out_of_workspace: bool,
}

impl HerEpisode {
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}

/// A sampled minibatch, row-major.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Batch {
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub next_obs: Vec<f32>,
    /// The transition left the workspace: no bootstrap, and a value of
    /// `−1 / (1 − γ)` (failing for ever), so that leaving the table is
    /// never a way out of the −1s.
    pub terminal: Vec<bool>,
    /// How many transitions had their goal relabelled.
    pub relabelled: usize,
}

/// Episodes up to a capacity in transitions, the oldest dropped first.
#[derive(Debug, Clone)]
pub struct HerBuffer {
    capacity: usize,
    episodes: VecDeque<HerEpisode>,
    transitions: usize,
    /// `ends[i]`: transitions in episodes `0..=i`.
    ends: Vec<usize>,
}

impl HerBuffer {
    pub fn new(capacity: usize) -> HerBuffer {
        HerBuffer {
            capacity: capacity.max(1),
            episodes: VecDeque::new(),
            transitions: 0,
            ends: Vec::new(),
        }
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.transitions
    }

    pub fn is_empty(&self) -> bool {
        self.transitions == 0
    }

    pub fn episodes(&self) -> usize {
        self.episodes.len()
    }

    /// Stores an episode (an empty one is ignored).
    pub fn push(&mut self, episode: HerEpisode) {
        if episode.is_empty() || episode.poses.len() != episode.len() + 1 || episode.pushers.len() != episode.len() + 1
        {
            return;
        }
        self.transitions += episode.len();
        self.episodes.push_back(episode);
        while self.transitions > self.capacity && self.episodes.len() > 1 {
            if let Some(old) = self.episodes.pop_front() {
                self.transitions -= old.len();
            }
        }
        let mut total = 0;
        self.ends = self
            .episodes
            .iter()
            .map(|e| {
                total += e.len();
                total
            })
            .collect();
    }

    /// `n` transitions drawn uniformly, goals relabelled by the `future`
    /// strategy with `k` relabelled goals per real one.
    pub fn sample(&self, n: usize, k: usize, exec: &Executor, ws: &Workspace, rng: &mut ChaCha8Rng) -> Batch {
        let mut b = Batch {
            obs: Vec::with_capacity(n * OBS),
            actions: Vec::with_capacity(n * ACTIONS),
            rewards: Vec::with_capacity(n),
            next_obs: Vec::with_capacity(n * OBS),
            terminal: Vec::with_capacity(n),
            relabelled: 0,
        };
        if self.transitions == 0 {
            return b;
        }
        let future = k as f64 / (k as f64 + 1.0);
        for _ in 0..n {
            let u = rng.random_range(0..self.transitions);
            let i = self.ends.partition_point(|&end| end <= u);
            let e = &self.episodes[i];
            let t = u - if i == 0 { 0 } else { self.ends[i - 1] };
            let goal = if rng.random::<f64>() < future {
                b.relabelled += 1;
                e.poses[rng.random_range(t + 1..=e.len())]
            } else {
                e.goal
            };
            b.obs.extend(observe(&e.poses[t], e.pushers[t], &goal, ws));
            b.actions.extend(e.actions[t]);
            b.rewards.push(reward(exec, &e.poses[t + 1], &goal));
            b.next_obs.extend(observe(&e.poses[t + 1], e.pushers[t + 1], &goal, ws));
            b.terminal.push(e.out_of_workspace && t + 1 == e.len());
        }
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::executor::ExecConfig;
    use crate::object::Object;
    use rand::SeedableRng;

    fn episode(n: usize, x0: f64) -> HerEpisode {
        HerEpisode {
            goal: Pose::new(1.0, 1.0, 0.0),
            poses: (0..=n).map(|i| Pose::new(x0 + i as f64 * 0.1, 0.0, 0.0)).collect(),
            pushers: (0..=n).map(|_| Point2::new(0.0, 0.0)).collect(),
            actions: (0..n).map(|i| [i as f32, 0.0]).collect(),
            out_of_workspace: true,
        }
    }

    #[test]
    fn future_goals_come_from_later_in_the_same_episode() {
        let exec = Executor::new(Object::builtin("T").unwrap(), ExecConfig::default()).unwrap();
        let ws = Workspace::default();
        let mut buf = HerBuffer::new(1000);
        buf.push(episode(5, 0.0));
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let b = buf.sample(2000, 4, &exec, &ws, &mut rng);
        // About 4/5 relabelled.
        assert!((1450..1750).contains(&b.relabelled), "{}", b.relabelled);
        let mut zero_rewards = 0;
        for i in 0..2000 {
            let t = b.actions[i * 2] as usize;
            // The real goal (1, 1) is never reached: a 0 reward is a
            // relabelled goal, and only the next pose itself (at most
            // 0.015 m from it) earns one, never an earlier pose.
            if b.rewards[i] == 0.0 {
                zero_rewards += 1;
                // Goal-frame error of s_{t+1} is zero.
                assert!(b.next_obs[i * OBS].abs() < 1e-6, "t {t}");
            }
            assert_eq!(b.terminal[i], t == 4, "only the last transition left the workspace");
        }
        // P(goal = s_{t+1}) = 4/5 · E[1 / (T − t)] over t uniform in 0..5.
        assert!(zero_rewards > 500, "{zero_rewards}");
    }

    #[test]
    fn the_oldest_episodes_go_first() {
        let mut buf = HerBuffer::new(10);
        for i in 0..4 {
            buf.push(episode(4, i as f64));
        }
        assert_eq!((buf.episodes(), buf.len()), (2, 8));
        assert_eq!(buf.episodes[0].poses[0].x, 2.0);
    }
}
