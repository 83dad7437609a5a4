//! Per-stage timings on the host, in the core's stage vocabulary.
//!
//! The core never reads a clock and owns the order of its stages; the host hangs a
//! [`StageClock`] (a [`StageProbe`] that reads [`Instant`] when the core enters and leaves each
//! stage) on the core's sequence (the CNN is the core's [`Stage::Features`], which calls the
//! host's network), and times the one span the core does not see: the whole frame.
//! [`StageTimes`] holds one value per [`Span`] (the core's [`Stage`]s plus the total) and is
//! serialised with the keys every report has used: `front_end`, `features`, `window`,
//! `matching`, `correspondences`, `pose`, `total`.

use std::time::Instant;

use eepnet_core::pipeline::{Stage, StageProbe};
use serde::ser::{Serialize, SerializeMap, Serializer};

/// What a timing covers: one of the core's stages, or the whole frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Span {
    /// A stage the core runs (the features: the host's network, called by the core).
    Stage(Stage),
    /// The whole frame, from the workspace view to the pose.
    Total,
}

impl Span {
    /// Every span in the order a frame runs them and reports list them: the core's stages,
    /// then the total.
    pub const ALL: [Span; Stage::COUNT + 1] = {
        let mut all = [Span::Total; Stage::COUNT + 1];
        let mut i = 0;
        while i < Stage::COUNT {
            all[i] = Span::Stage(Stage::ALL[i]);
            i += 1;
        }
        all
    };

    /// Its key in JSON reports ([`Stage::key`] for a stage).
    pub const fn key(self) -> &'static str {
        match self {
            Span::Stage(s) => s.key(),
            Span::Total => "total",
        }
    }

    /// A short name for tables ([`Stage::name`] for a stage).
    pub const fn name(self) -> &'static str {
        match self {
            Span::Stage(s) => s.name(),
            Span::Total => "total",
        }
    }
}

/// One value per [`Span`]: milliseconds of one frame ([`StageTimings`]) or their statistics
/// over many (`report::eval::StageLatency`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes<T> {
    /// The core's stages, by [`Stage::index`]; a stage that did not run keeps the default
    /// (0 ms; the window stage when it is off).
    pub stages: [T; Stage::COUNT],
    /// [`Span::Total`].
    pub total: T,
}

/// Milliseconds of one frame per span. A stage that fails keeps the time it ran.
pub type StageTimings = StageTimes<f64>;

impl<T> StageTimes<T> {
    /// The value for `span`.
    pub fn get(&self, span: Span) -> &T {
        match span {
            Span::Stage(s) => self.stage(s),
            Span::Total => &self.total,
        }
    }

    /// The value for one of the core's stages.
    pub fn stage(&self, stage: Stage) -> &T {
        &self.stages[stage.index()]
    }

    /// The value for one of the core's stages, writable.
    pub fn stage_mut(&mut self, stage: Stage) -> &mut T {
        &mut self.stages[stage.index()]
    }

    /// Every span's value from `f`.
    pub fn from_fn(mut f: impl FnMut(Span) -> T) -> Self {
        Self {
            stages: Stage::ALL.map(|s| f(Span::Stage(s))),
            total: f(Span::Total),
        }
    }
}

impl<T: Serialize> Serialize for StageTimes<T> {
    /// A map from [`Span::key`] to the value, in [`Span::ALL`] order.
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(Span::ALL.len()))?;
        for span in Span::ALL {
            map.serialize_entry(span.key(), self.get(span))?;
        }
        map.end()
    }
}

/// Milliseconds since `t`.
pub fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// A [`StageProbe`] that times each stage the core runs with [`Instant`], into
/// [`StageClock::ms`] (the total is the caller's to fill).
#[derive(Debug, Clone, Default)]
pub struct StageClock {
    entered: Option<Instant>,
    /// The timings so far.
    pub ms: StageTimings,
}

impl StageProbe for StageClock {
    fn enter(&mut self, _stage: Stage) {
        self.entered = Some(Instant::now());
    }

    fn exit(&mut self, stage: Stage) {
        if let Some(t) = self.entered.take() {
            // A stage that runs more than once a frame (guided matching's rounds) sums.
            *self.ms.stage_mut(stage) += ms_since(t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn serialises_with_the_report_keys_in_order() {
        let t = StageTimings::from_fn(|s| match s {
            Span::Stage(st) => st.index() as f64,
            Span::Total => 20.0,
        });
        let j = serde_json::to_string(&t).unwrap();
        assert_eq!(
            j,
            r#"{"front_end":0.0,"features":1.0,"window":2.0,"azimuth":3.0,"prior":4.0,"matching":5.0,"correspondences":6.0,"pose":7.0,"select":8.0,"total":20.0}"#
        );
    }

    #[test]
    fn the_clock_times_each_stage_it_is_told_about() {
        let mut c = StageClock::default();
        c.enter(Stage::Matching);
        std::thread::sleep(std::time::Duration::from_millis(2));
        c.exit(Stage::Matching);
        assert!(*c.ms.stage(Stage::Matching) >= 2.0);
        assert_eq!(*c.ms.stage(Stage::Pose), 0.0);
    }
}
