//! The cell as the link last heard it: taking events into the link's
//! state, and reading the status, height, completion, poses and pusher
//! position they report.

use super::{CellLink, Event, HISTORY};
use std::time::Instant;
use switchpush_cell::msg::{CellStatus, HaltCause, PusherHeight, PusherState};
use switchpush_core::geometry::Pose;
use switchpush_core::plant::mean_pose;

impl CellLink {
    /// Takes an event into the link's state.
    pub(super) fn absorb(&mut self, e: Event) {
        match e {
            Event::Heartbeat(h, at) => self.heartbeat = Some((h, at)),
            Event::Mocap(m, at) => {
                if m.quality.is_none_or(|q| q >= self.config.min_quality)
                    && self.mocap.back().is_none_or(|(last, _)| m.seq > last.seq || m.seq == 0)
                {
                    if self.mocap.len() == HISTORY {
                        self.mocap.pop_front();
                    }
                    self.mocap.push_back((m, at));
                }
            }
            Event::Pusher(p, at) => {
                if self
                    .pusher
                    .as_ref()
                    .is_none_or(|(last, _)| p.seq > last.seq || p.seq == 0)
                {
                    let by_halt = |s: &PusherState| {
                        s.status == CellStatus::Halted as i32 && s.halt_cause == HaltCause::HaltCommand as i32
                    };
                    // Newly halted by a HALT that is not our last command (a
                    // HALT from a controller without the claim leaves
                    // last_command_seq alone; revision 2 cells set it to
                    // the other controller's seq).
                    if by_halt(&p)
                        && p.last_command_seq != self.our_halt
                        && self.pusher.as_ref().is_some_and(|(q, _)| !by_halt(q))
                    {
                        self.foreign_halt = true;
                    }
                    self.pusher = Some((p, at));
                }
            }
            // A changed description mid-episode is not followed: the
            // episode runs under the one it started with.
            Event::Description(_) | Event::Cancel(_) => {}
        }
    }

    /// The cell's status: the pusher state's (revision 2), else the
    /// heartbeat's.
    pub(crate) fn status(&self) -> CellStatus {
        let from_state = self
            .pusher
            .as_ref()
            .map(|(p, _)| CellStatus::try_from(p.status).unwrap_or(CellStatus::Unspecified))
            .filter(|s| *s != CellStatus::Unspecified);
        from_state.unwrap_or_else(|| {
            self.heartbeat
                .as_ref()
                .map(|(h, _)| CellStatus::try_from(h.status).unwrap_or(CellStatus::Unspecified))
                .unwrap_or(CellStatus::Unspecified)
        })
    }

    pub(super) fn halt_cause(&self) -> HaltCause {
        let of_state = self
            .pusher
            .as_ref()
            .map(|(p, _)| HaltCause::try_from(p.halt_cause).unwrap_or(HaltCause::Unspecified))
            .unwrap_or(HaltCause::Unspecified);
        if of_state != HaltCause::Unspecified {
            return of_state;
        }
        self.heartbeat
            .as_ref()
            .map(|(h, _)| HaltCause::try_from(h.halt_cause).unwrap_or(HaltCause::Unspecified))
            .unwrap_or(HaltCause::Unspecified)
    }

    /// The pusher's height as the cell reports it; a revision 1 cell that
    /// does not say: lifted, or lowered when it is still and not lifted.
    pub(crate) fn height(&self) -> PusherHeight {
        let Some((p, _)) = &self.pusher else {
            return PusherHeight::Unspecified;
        };
        match PusherHeight::try_from(p.height).unwrap_or(PusherHeight::Unspecified) {
            PusherHeight::Unspecified if p.lifted => PusherHeight::Lifted,
            PusherHeight::Unspecified if !p.moving => PusherHeight::Lowered,
            PusherHeight::Unspecified => PusherHeight::Between,
            h => h,
        }
    }

    /// Whether motion `seq` has completed as the cell reports it.
    pub(crate) fn completed(&self, seq: u64) -> bool {
        self.pusher
            .as_ref()
            .is_some_and(|(p, _)| p.last_command_seq >= seq && !p.moving && self.status() == CellStatus::Ready)
    }

    /// The latest mocap pose.
    pub(crate) fn pose(&self) -> Pose {
        self.mocap
            .back()
            .map(|(m, _)| Pose::new(m.x, m.y, m.theta))
            .unwrap_or_else(|| Pose::new(0.0, 0.0, 0.0))
    }

    /// The mean of the latest `n` samples that arrived after `since`
    /// (all of the latest `n` if `since` is `None`), and how many it took.
    pub(crate) fn mean_since(&self, since: Option<Instant>, n: usize) -> Option<(Pose, usize)> {
        let poses = self.poses_since(since, n);
        mean_pose(&poses).map(|p| (p, poses.len()))
    }

    /// The last `n` samples that arrived after `since` (newest first).
    pub(crate) fn poses_since(&self, since: Option<Instant>, n: usize) -> Vec<Pose> {
        self.mocap
            .iter()
            .rev()
            .filter(|(_, at)| since.is_none_or(|s| *at > s))
            .take(n)
            .map(|(m, _)| Pose::new(m.x, m.y, m.theta))
            .collect()
    }

    /// Pusher centre, and when that state arrived.
    pub(crate) fn pusher_at(&self) -> (f64, f64, Option<Instant>) {
        self.pusher
            .as_ref()
            .map(|(p, at)| (p.x, p.y, Some(*at)))
            .unwrap_or((f64::NAN, f64::NAN, None))
    }
}
