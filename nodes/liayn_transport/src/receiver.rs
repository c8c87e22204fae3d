//! A weights topic with its decoder: what a node loading a network subscribes to.

use std::time::{Duration, Instant};

use liayn_msgs::msg::Weights;

use crate::transport::{RecvError, Subscription};
use crate::weights::{ReceivedWeights, WeightsDecoder, WeightsError};

/// Receives one parameter set: each message is validated by the decoder; a refused one
/// is logged as an error (topic, set, version, tensor, problem) and counted, and the
/// receiver goes on with the next.
pub struct WeightsReceiver {
    subscription: Subscription<Weights>,
    decoder: WeightsDecoder,
    refused: u64,
    last_refusal: Option<WeightsError>,
}

impl WeightsReceiver {
    pub fn new(subscription: Subscription<Weights>, decoder: WeightsDecoder) -> WeightsReceiver {
        WeightsReceiver {
            subscription,
            decoder,
            refused: 0,
            last_refusal: None,
        }
    }

    pub fn subscription(&self) -> &Subscription<Weights> {
        &self.subscription
    }

    pub fn decoder(&self) -> &WeightsDecoder {
        &self.decoder
    }

    /// Messages refused so far.
    pub fn refused(&self) -> u64 {
        self.refused
    }

    pub fn last_refusal(&self) -> Option<&WeightsError> {
        self.last_refusal.as_ref()
    }

    fn offer(&mut self, msg: Weights) -> Option<ReceivedWeights> {
        match self.decoder.decode(msg) {
            Ok(w) => Some(w),
            Err(e) => {
                tracing::error!("{}: {e}", self.subscription.topic());
                self.refused += 1;
                self.last_refusal = Some(e);
                None
            }
        }
    }

    /// Takes every message waiting and returns the newest accepted one, if any.
    pub fn poll(&mut self) -> Result<Option<ReceivedWeights>, RecvError> {
        let mut newest = None;
        while let Some(msg) = self.subscription.try_recv()? {
            if let Some(w) = self.offer(msg) {
                newest = Some(w);
            }
        }
        Ok(newest)
    }

    /// Waits up to `timeout` for weights it accepts (then takes whatever else waits).
    pub fn recv_timeout(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<ReceivedWeights>, RecvError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(w) = self.poll()? {
                return Ok(Some(w));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            if let Some(msg) = self.subscription.recv_timeout(left)? {
                if let Some(w) = self.offer(msg) {
                    return Ok(self.poll()?.or(Some(w)));
                }
            }
        }
    }
}
