//! The frame loop against embedded-hal 1.0, and simulated parts for it.
//!
//! On an ECU the camera (or the LiDAR's sync output) raises a frame-trigger line when a frame's
//! data has landed in the input buffers. The loop polls that line ([`InputPin`]), sleeping
//! [`DelayNs`] between polls, and on each rising edge runs one frame on the static workspace.
//! embedded-hal 1.0 has no clock trait, and the loop needs none: the polling budget bounds the
//! wait ([`LoopError::TriggerTimeout`]).
//!
//! [`SimTrigger`] and [`SimDelay`] stand in for the board: a line that rises every `period`
//! polls, and a delay that adds the requested time to a simulated clock instead of sleeping.

use core::convert::Infallible;

use eepnet_core::pipeline::{Registrar, Workspace};
use embedded_hal::delay::DelayNs;
use embedded_hal::digital::{ErrorType, InputPin};

use crate::frame::{process_frame, FrameInputs, FrameOutcome};
use eepnet_core::pipeline::StageProbe;

/// Where a frame's inputs come from (on a board: the buffers the drivers and the accelerator
/// filled; in the simulator: a recording).
pub trait FrameSource {
    /// Why no frame could be had.
    type Error;
    /// The inputs of the frame whose trigger just rose.
    fn inputs(&mut self) -> Result<FrameInputs<'_>, Self::Error>;
}

/// Why the loop stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopError<PE, SE> {
    /// The trigger pin failed.
    Pin(PE),
    /// No rising edge within the polling budget.
    TriggerTimeout {
        /// Polls made.
        polls: u32,
    },
    /// The frame source failed.
    Source(SE),
}

/// The firmware's main loop: wait for the trigger, run a frame, hand the outcome on.
#[derive(Debug)]
pub struct FrameLoop<P, D> {
    trigger: P,
    delay: D,
    poll_interval_us: u32,
    max_polls: u32,
    was_high: bool,
}

impl<P: InputPin, D: DelayNs> FrameLoop<P, D> {
    /// A loop polling `trigger` every `poll_interval_us` microseconds, giving up after
    /// `max_polls` polls without a rising edge.
    pub fn new(trigger: P, delay: D, poll_interval_us: u32, max_polls: u32) -> Self {
        Self {
            trigger,
            delay,
            poll_interval_us,
            max_polls,
            was_high: true, // a line already high at start is not an edge
        }
    }

    /// Waits for the next rising edge; returns the number of polls it took.
    pub fn wait_for_trigger<SE>(&mut self) -> Result<u32, LoopError<P::Error, SE>> {
        for polls in 1..=self.max_polls {
            let high = self.trigger.is_high().map_err(LoopError::Pin)?;
            let rising = high && !self.was_high;
            self.was_high = high;
            if rising {
                return Ok(polls);
            }
            self.delay.delay_us(self.poll_interval_us);
        }
        Err(LoopError::TriggerTimeout {
            polls: self.max_polls,
        })
    }

    /// Waits for one trigger and runs one frame.
    pub fn step<S: FrameSource, Q: StageProbe>(
        &mut self,
        registrar: &Registrar,
        ws: &mut Workspace<'_>,
        source: &mut S,
        probe: &mut Q,
    ) -> Result<FrameOutcome, LoopError<P::Error, S::Error>> {
        self.wait_for_trigger()?;
        let inputs = source.inputs().map_err(LoopError::Source)?;
        Ok(process_frame(registrar, ws, &inputs, probe))
    }

    /// Runs `frames` frames, handing each outcome to `sink` with its number; returns how many
    /// ran.
    pub fn run<S: FrameSource, Q: StageProbe>(
        &mut self,
        registrar: &Registrar,
        ws: &mut Workspace<'_>,
        source: &mut S,
        probe: &mut Q,
        frames: usize,
        mut sink: impl FnMut(usize, &FrameOutcome),
    ) -> Result<usize, LoopError<P::Error, S::Error>> {
        for i in 0..frames {
            let out = self.step(registrar, ws, source, probe)?;
            sink(i, &out);
        }
        Ok(frames)
    }

    /// The pin and the delay back.
    pub fn into_parts(self) -> (P, D) {
        (self.trigger, self.delay)
    }
}

/// A simulated frame-trigger line: high for `high_polls` reads out of every `period_polls`
/// (the first `period_polls - high_polls` reads low).
#[derive(Debug, Clone, Copy)]
pub struct SimTrigger {
    period_polls: u32,
    high_polls: u32,
    reads: u64,
}

impl SimTrigger {
    /// A line with the given period and high time, in polls (`high_polls < period_polls`).
    pub const fn new(period_polls: u32, high_polls: u32) -> Self {
        Self {
            period_polls,
            high_polls,
            reads: 0,
        }
    }

    /// A line that never rises.
    pub const fn stuck_low() -> Self {
        Self::new(1, 0)
    }

    /// Reads so far.
    pub fn reads(&self) -> u64 {
        self.reads
    }
}

impl ErrorType for SimTrigger {
    type Error = Infallible;
}

impl InputPin for SimTrigger {
    fn is_high(&mut self) -> Result<bool, Infallible> {
        let period = u64::from(self.period_polls.max(1));
        let phase = self.reads % period;
        self.reads += 1;
        Ok(phase >= period - u64::from(self.high_polls.min(self.period_polls)))
    }

    fn is_low(&mut self) -> Result<bool, Infallible> {
        self.is_high().map(|h| !h)
    }
}

/// A simulated delay: adds the requested time to a clock, never sleeps.
#[derive(Debug, Clone, Copy, Default)]
pub struct SimDelay {
    elapsed_ns: u64,
}

impl SimDelay {
    /// A clock at zero.
    pub const fn new() -> Self {
        Self { elapsed_ns: 0 }
    }

    /// Simulated time slept so far, nanoseconds.
    pub fn elapsed_ns(&self) -> u64 {
        self.elapsed_ns
    }
}

impl DelayNs for SimDelay {
    fn delay_ns(&mut self, ns: u32) {
        self.elapsed_ns = self.elapsed_ns.saturating_add(u64::from(ns));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_trigger_rises_once_per_period() {
        let mut t = SimTrigger::new(10, 3);
        let mut highs = [false; 30];
        for h in highs.iter_mut() {
            *h = t.is_high().unwrap();
        }
        let rising = (1..30).filter(|&i| highs[i] && !highs[i - 1]).count();
        assert_eq!(rising, 3);
        assert_eq!(highs.iter().filter(|&&h| h).count(), 9);
        assert!(!SimTrigger::stuck_low().is_high().unwrap());
    }

    #[test]
    fn the_loop_waits_for_a_rising_edge_and_sleeps_between_polls() {
        let mut lp = FrameLoop::new(SimTrigger::new(10, 3), SimDelay::new(), 100, 50);
        let polls = lp.wait_for_trigger::<()>().unwrap();
        assert_eq!(polls, 8); // reads 0..=6 low, read 7 high
        let polls = lp.wait_for_trigger::<()>().unwrap();
        assert_eq!(polls, 10); // one period later
        let (_, d) = lp.into_parts();
        assert_eq!(d.elapsed_ns(), (7 + 9) * 100_000);
    }
}
