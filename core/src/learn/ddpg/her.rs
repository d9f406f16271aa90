//! Hindsight experience replay (Andrychowicz et al. 2017) with the
//! `future` strategy: whole episodes are stored, and a sampled transition
//! `(s_t, a_t, s_{t+1})` keeps its episode's goal with probability
//! `1 / (k + 1)`; otherwise its goal becomes a pose the object reached
//! later in the same episode (uniform over steps `t + 1 … T`), and its
//! reward is recomputed for that goal.
//!
//! With `n`-step returns (`DdpgConfig::n_step`, 1 by default) a sampled
//! transition carries the discounted sum of the `m = min(n, T − t)`
//! rewards after `s_t` for its (relabelled) goal, `s_{t+m}` to bootstrap
//! from, and `γ^m`: the target is `Σ γ^i r_{t+i} + γ^m Q⁻(s_{t+m}, π⁻)`.
//! The sum follows the exploring policy for `m − 1` steps, a bias the
//! value pays for propagating a goal's reward `n` steps per update
//! instead of one (the usual trade in multi-step HER).

use super::env::{ACTIONS, OBS, Scene, observe, reward};
use crate::executor::Executor;
use crate::geometry::Pose;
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
    /// The discounted sum of the rewards up to the bootstrap state.
    pub rewards: Vec<f32>,
    /// The state the target bootstraps from, `m` steps on.
    pub next_obs: Vec<f32>,
    /// `γ^m` for that state.
    pub discounts: Vec<f32>,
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

    /// The capacity in transitions.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The episodes as little-endian bytes, for a checkpoint: per episode
    /// its length `T` (u32), whether it left the table (u8), the goal
    /// (3 f64), `T + 1` poses (3 f64), `T + 1` pusher centres (2 f64) and
    /// `T` actions (2 f32), oldest first. Exact: a resumed run samples
    /// what the uninterrupted one would.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.transitions * 48 + self.episodes.len() * 69);
        let f64s = |out: &mut Vec<u8>, v: &[f64]| v.iter().for_each(|x| out.extend(x.to_le_bytes()));
        for e in &self.episodes {
            out.extend((e.len() as u32).to_le_bytes());
            out.push(e.out_of_workspace as u8);
            f64s(&mut out, &e.goal.as_array());
            for p in &e.poses {
                f64s(&mut out, &p.as_array());
            }
            for q in &e.pushers {
                f64s(&mut out, &[q.x, q.y]);
            }
            for a in &e.actions {
                a.iter().for_each(|x| out.extend(x.to_le_bytes()));
            }
        }
        out
    }

    /// The buffer [`to_bytes`](Self::to_bytes) wrote, with `capacity`;
    /// a truncated or malformed record is an error saying where.
    pub fn from_bytes(capacity: usize, bytes: &[u8]) -> Result<HerBuffer, String> {
        struct Reader<'a>(&'a [u8], usize);
        impl Reader<'_> {
            fn take<const N: usize>(&mut self) -> Result<[u8; N], String> {
                let end = self.1 + N;
                let chunk = self
                    .0
                    .get(self.1..end)
                    .ok_or_else(|| format!("truncated at byte {} of {}", self.1, self.0.len()))?;
                self.1 = end;
                Ok(chunk.try_into().unwrap_or([0; N]))
            }
            fn f64(&mut self) -> Result<f64, String> {
                let v = f64::from_le_bytes(self.take()?);
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(format!("a non-finite number before byte {}", self.1))
                }
            }
            fn pose(&mut self) -> Result<Pose, String> {
                Ok(Pose::new(self.f64()?, self.f64()?, self.f64()?))
            }
        }
        let mut r = Reader(bytes, 0);
        let mut buf = HerBuffer::new(capacity);
        while r.1 < bytes.len() {
            let n = u32::from_le_bytes(r.take()?) as usize;
            // Each step holds at least 48 bytes: a length past the end is
            // corrupt, not a reason to allocate.
            if n == 0 || n > (bytes.len() - r.1) / 48 {
                return Err(format!("an episode of {n} steps at byte {}", r.1 - 4));
            }
            let out_of_workspace = match r.take::<1>()?[0] {
                0 => false,
                1 => true,
                b => return Err(format!("an episode's end flag is {b}")),
            };
            let goal = r.pose()?;
            let poses = (0..=n).map(|_| r.pose()).collect::<Result<Vec<_>, _>>()?;
            let pushers = (0..=n)
                .map(|_| Ok(Point2::new(r.f64()?, r.f64()?)))
                .collect::<Result<Vec<_>, String>>()?;
            let actions = (0..n)
                .map(|_| Ok([f32::from_le_bytes(r.take()?), f32::from_le_bytes(r.take()?)]))
                .collect::<Result<Vec<_>, String>>()?;
            buf.push(HerEpisode {
                goal,
                poses,
                pushers,
                actions,
                out_of_workspace,
            });
        }
        Ok(buf)
    }

    /// `n` transitions drawn uniformly, goals relabelled by the `future`
    /// strategy with `k` relabelled goals per real one, each with the
    /// return of up to `steps` rewards discounted by `gamma` (see the
    /// module docs; `steps` = 1 is one-step TD).
    #[allow(clippy::too_many_arguments)]
    pub fn sample(
        &self,
        n: usize,
        k: usize,
        steps: usize,
        gamma: f64,
        exec: &Executor,
        scene: &Scene,
        rng: &mut ChaCha8Rng,
    ) -> Batch {
        let mut b = Batch {
            obs: Vec::with_capacity(n * OBS),
            actions: Vec::with_capacity(n * ACTIONS),
            rewards: Vec::with_capacity(n),
            next_obs: Vec::with_capacity(n * OBS),
            discounts: Vec::with_capacity(n),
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
            let m = steps.clamp(1, e.len() - t);
            let (mut ret, mut discount) = (0.0f64, 1.0f64);
            for pose in &e.poses[t + 1..=t + m] {
                ret += discount * reward(exec, pose, &goal) as f64;
                discount *= gamma;
            }
            b.obs.extend(observe(&e.poses[t], e.pushers[t], &goal, scene));
            b.actions.extend(e.actions[t]);
            b.rewards.push(ret as f32);
            b.next_obs
                .extend(observe(&e.poses[t + m], e.pushers[t + m], &goal, scene));
            b.discounts.push(discount as f32);
            b.terminal.push(e.out_of_workspace && t + m == e.len());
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
        let scene = Scene::simulated(&exec);
        let mut buf = HerBuffer::new(1000);
        buf.push(episode(5, 0.0));
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let b = buf.sample(2000, 4, 1, 0.98, &exec, &scene, &mut rng);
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
    fn n_step_returns_sum_the_discounted_rewards_up_to_the_episodes_end() {
        let exec = Executor::new(Object::builtin("T").unwrap(), ExecConfig::default()).unwrap();
        let scene = Scene::simulated(&exec);
        let mut buf = HerBuffer::new(1000);
        buf.push(episode(5, 0.0));
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        // k = 0: the real goal (1, 1), never reached, so every reward is −1.
        let b = buf.sample(500, 0, 3, 0.5, &exec, &scene, &mut rng);
        let mut seen = [false; 5];
        for i in 0..500 {
            let t = b.actions[i * 2] as usize;
            seen[t] = true;
            let m = 3.min(5 - t);
            let want: f32 = (0..m).map(|j| -(0.5f32.powi(j as i32))).sum();
            assert!(
                (b.rewards[i] - want).abs() < 1e-6,
                "t {t}: {} against {want}",
                b.rewards[i]
            );
            assert!((b.discounts[i] - 0.5f32.powi(m as i32)).abs() < 1e-6, "t {t}");
            // The bootstrap state is s_{t+m}: x = 0.1 (t + m), 1 m short of the goal.
            let x = 0.1 * (t + m) as f32;
            assert!((b.next_obs[i * OBS] - (x - 1.0) / 0.25).abs() < 1e-5, "t {t}");
            // The episode left the table on its last step: every return that
            // reaches it is terminal, from t = 2 on with 3 steps.
            assert_eq!(b.terminal[i], t + m == 5, "t {t}");
        }
        assert_eq!(seen, [true; 5]);
    }

    #[test]
    fn a_buffer_survives_its_bytes_and_refuses_truncated_ones() {
        let mut buf = HerBuffer::new(100);
        for i in 0..3 {
            buf.push(episode(4 + i, i as f64));
        }
        let bytes = buf.to_bytes();
        let back = HerBuffer::from_bytes(100, &bytes).unwrap();
        assert_eq!((back.len(), back.episodes()), (buf.len(), buf.episodes()));
        assert_eq!(back.episodes, buf.episodes);
        // Sampling from the copy draws the same batch.
        let exec = Executor::new(Object::builtin("T").unwrap(), ExecConfig::default()).unwrap();
        let scene = Scene::simulated(&exec);
        let draw = |b: &HerBuffer| b.sample(64, 4, 3, 0.98, &exec, &scene, &mut ChaCha8Rng::seed_from_u64(9));
        assert_eq!(draw(&back), draw(&buf));
        let e = HerBuffer::from_bytes(100, &bytes[..bytes.len() - 3]).unwrap_err();
        assert!(e.contains("truncated") || e.contains("steps"), "{e}");
        let mut huge = bytes.clone();
        huge[..4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(HerBuffer::from_bytes(100, &huge).unwrap_err().contains("steps"));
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
