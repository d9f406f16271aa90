//! Exclusive control (revision 3, `claim_ttl_s > 0`): taking the claim
//! when the link opens, renewing it while the link waits, and releasing it.

use super::{CellLink, Event};
use crate::live::LiveError;
use std::time::{Duration, Instant};
use switchpush_cell::encode;
use switchpush_cell::msg::CellClaim;
use zenoh::Wait;

impl CellLink {
    /// Whether the cell serves one controller at a time (revision 3).
    fn claims(&self) -> bool {
        self.description.claim_ttl_s > 0.0
    }

    fn claim_period(&self) -> Duration {
        Duration::from_secs_f64((self.description.claim_ttl_s / 4.0).clamp(0.01, 60.0))
    }

    fn put_claim(&mut self, release: bool) {
        let c = CellClaim {
            controller: self.name.clone(),
            release,
            stamp: 0.0,
        };
        if let Err(e) = self.claim_publisher.put(encode(&c)).wait() {
            tracing::warn!(cell = %self.keys.cell_id, "could not publish a claim: {e}");
        }
    }

    /// Claims the cell (revision 3): publishes the claim until a heartbeat
    /// names us the holder, up to the connect timeout.
    pub(super) fn claim(&mut self) -> Result<(), LiveError> {
        if !self.claims() {
            return Ok(());
        }
        let deadline = Instant::now() + self.config.connect_timeout;
        let mut next = Instant::now();
        loop {
            let now = Instant::now();
            if now >= next {
                self.put_claim(false);
                next = now + Duration::from_millis(100);
            }
            if let Some((h, _)) = &self.heartbeat
                && h.claimed_by == self.name
            {
                self.claimed = Some(now);
                return Ok(());
            }
            if now >= deadline {
                let (holder, left) = self
                    .heartbeat
                    .as_ref()
                    .map(|(h, _)| (h.claimed_by.clone(), h.claim_remaining_s))
                    .unwrap_or_default();
                let message = if holder.is_empty() {
                    format!(
                        "the cell did not grant our claim ({}) within {:.1} s",
                        self.name,
                        self.config.connect_timeout.as_secs_f64()
                    )
                } else {
                    format!(
                        "the cell is claimed by {holder:?} ({left:.1} s left unless renewed): another controller is using it"
                    )
                };
                return Err(self.cell_error(message));
            }
            match self.rx.recv_timeout(Duration::from_millis(5).min(deadline - now)) {
                Ok(Event::Cancel(reason)) => return Err(self.cell_error(reason)),
                Ok(e) => self.absorb(e),
                Err(_) => {}
            }
        }
    }

    /// Renews our claim when it is due.
    pub(super) fn renew_claim(&mut self, now: Instant) {
        if let Some(sent) = self.claimed
            && now - sent >= self.claim_period()
        {
            self.put_claim(false);
            self.claimed = Some(now);
        }
    }

    /// Gives the claim up (also done when the link is dropped).
    pub fn release(&mut self) {
        if self.claimed.take().is_some() {
            self.put_claim(true);
        }
    }
}
