//! A uniform experience-replay buffer (a ring of the latest transitions).

use super::LearnError;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// One MDP step `(s, c, R, s′, terminal)`; states are the network inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    pub state: [f32; 3],
    /// Index into the object's push points.
    pub action: u32,
    pub reward: f32,
    pub next: [f32; 3],
    /// Goal or out of workspace: the target does not bootstrap.
    pub terminal: bool,
    /// The push points feasible in `next` (bit i: point index i), so the
    /// bootstrap target maximises over the choices the executor would
    /// allow there, as the policy's argmax does; [`ALL_FEASIBLE`] when
    /// every point is (or no mask was recorded).
    pub next_mask: u64,
}

/// A next-state mask with every push point feasible.
pub const ALL_FEASIBLE: u64 = u64::MAX;

/// The feasibility mask of a state as [`Transition::next_mask`] keeps it.
pub fn mask_bits(mask: &[bool]) -> u64 {
    mask.iter()
        .take(64)
        .enumerate()
        .fold(0, |bits, (i, &ok)| if ok { bits | 1 << i } else { bits })
}

/// Bytes of a record without the mask (checkpoint version 1).
const RECORD_V1: usize = 4 * 3 + 4 + 4 + 4 * 3 + 1;
/// Bytes of a record with the mask (version 2).
const RECORD: usize = RECORD_V1 + 8;

/// The buffer: at most `capacity` transitions, the oldest overwritten.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayBuffer {
    capacity: usize,
    items: Vec<Transition>,
    /// Where the next push goes once full.
    next: usize,
}

impl ReplayBuffer {
    pub fn new(capacity: usize) -> ReplayBuffer {
        ReplayBuffer {
            capacity: capacity.max(1),
            items: Vec::new(),
            next: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.items.len()
    }

    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub fn push(&mut self, t: Transition) {
        if self.items.len() < self.capacity {
            self.items.push(t);
        } else {
            self.items[self.next] = t;
        }
        self.next = (self.next + 1) % self.capacity;
    }

    pub fn get(&self, i: usize) -> Option<&Transition> {
        self.items.get(i)
    }

    /// `n` indices drawn uniformly with replacement (empty if the buffer is).
    pub fn sample(&self, n: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
        if self.items.is_empty() {
            return Vec::new();
        }
        (0..n).map(|_| rng.random_range(0..self.items.len())).collect()
    }

    /// Little-endian bytes: per transition `state, action, reward, next,
    /// terminal, next_mask` (41 bytes), in buffer order.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.items.len() * RECORD);
        for t in &self.items {
            for v in t.state {
                out.extend_from_slice(&v.to_le_bytes());
            }
            out.extend_from_slice(&t.action.to_le_bytes());
            out.extend_from_slice(&t.reward.to_le_bytes());
            for v in t.next {
                out.extend_from_slice(&v.to_le_bytes());
            }
            out.push(t.terminal as u8);
            out.extend_from_slice(&t.next_mask.to_le_bytes());
        }
        out
    }

    /// The inverse of [`to_bytes`](Self::to_bytes); `with_masks: false`
    /// reads version 1 records (no mask: every point feasible).
    pub fn from_bytes(
        capacity: usize,
        next: usize,
        bytes: &[u8],
        actions: usize,
        with_masks: bool,
    ) -> Result<ReplayBuffer, LearnError> {
        let bad = |m: String| LearnError::Network(format!("replay buffer: {m}"));
        let record = if with_masks { RECORD } else { RECORD_V1 };
        if !bytes.len().is_multiple_of(record) {
            return Err(bad(format!(
                "{} bytes is not a whole number of transitions",
                bytes.len()
            )));
        }
        let n = bytes.len() / record;
        if n > capacity || next >= capacity.max(1) || (n < capacity && next != n % capacity.max(1)) {
            return Err(bad(format!(
                "{n} transitions, capacity {capacity}, next {next} are inconsistent"
            )));
        }
        let f = |c: &[u8]| f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        let mut items = Vec::with_capacity(n);
        for r in bytes.chunks_exact(record) {
            let t = Transition {
                state: [f(&r[0..4]), f(&r[4..8]), f(&r[8..12])],
                action: u32::from_le_bytes([r[12], r[13], r[14], r[15]]),
                reward: f(&r[16..20]),
                next: [f(&r[20..24]), f(&r[24..28]), f(&r[28..32])],
                terminal: match r[32] {
                    0 => false,
                    1 => true,
                    v => return Err(bad(format!("terminal flag {v}"))),
                },
                next_mask: match r.get(RECORD_V1..RECORD) {
                    Some(m) => u64::from_le_bytes(m.try_into().map_err(|_| bad("mask".into()))?),
                    None => ALL_FEASIBLE,
                },
            };
            if t.action as usize >= actions {
                return Err(bad(format!("action {} with {actions} push points", t.action)));
            }
            if t.state.iter().chain(&t.next).chain([&t.reward]).any(|v| !v.is_finite()) {
                return Err(bad("a value is not finite".into()));
            }
            items.push(t);
        }
        Ok(ReplayBuffer {
            capacity: capacity.max(1),
            items,
            next,
        })
    }

    /// Where the next push goes (for checkpoints).
    pub fn next_slot(&self) -> usize {
        self.next
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(i: u32) -> Transition {
        Transition {
            state: [i as f32, 0.5, -0.25],
            action: i % 6,
            reward: -1.0 + i as f32,
            next: [0.1, 0.2, i as f32],
            terminal: i.is_multiple_of(2),
            next_mask: 0b101 << (i % 3),
        }
    }

    #[test]
    fn ring_overwrites_the_oldest_and_round_trips() {
        let mut b = ReplayBuffer::new(3);
        for i in 0..5 {
            b.push(t(i));
        }
        assert_eq!(b.len(), 3);
        assert_eq!(b.get(0), Some(&t(3)));
        assert_eq!(b.get(1), Some(&t(4)));
        assert_eq!(b.get(2), Some(&t(2)));
        let back = ReplayBuffer::from_bytes(3, b.next_slot(), &b.to_bytes(), 6, true).unwrap();
        assert_eq!(back, b);
        assert!(ReplayBuffer::from_bytes(3, 0, &b.to_bytes()[1..], 6, true).is_err());
        assert!(ReplayBuffer::from_bytes(3, b.next_slot(), &b.to_bytes(), 2, true).is_err());
        // Version 1 records (no mask) read with every point feasible.
        let v1: Vec<u8> = b
            .to_bytes()
            .chunks(RECORD)
            .flat_map(|r| r[..RECORD_V1].to_vec())
            .collect();
        let old = ReplayBuffer::from_bytes(3, b.next_slot(), &v1, 6, false).unwrap();
        assert_eq!(
            old.get(0).map(|t| (t.state, t.next_mask)),
            Some((t(3).state, ALL_FEASIBLE))
        );
    }

    #[test]
    fn mask_bits_set_one_bit_per_feasible_point() {
        assert_eq!(mask_bits(&[true, false, true, true]), 0b1101);
        assert_eq!(mask_bits(&[]), 0);
    }
}
