//! One frame through the [`FrameLoop`](crate::hal::FrameLoop) with simulated pins, on the
//! image's statics, with its stack painted and its allocator calls counted.

#[allow(unused_imports)]
use std::prelude::rust_2021::*;
#[allow(unused_imports)]
use std::{format, vec};

use std::convert::Infallible;
use std::sync::Mutex;

use eepnet_core::pipeline::Registrar;

use super::alloc::thread_calls;
use super::recording::RecordMeta;
use super::stack::{paint, run_on_painted_thread, used_since, Painted};
use crate::frame::{slot, FrameInputs, FrameOutcome, STAGES};
use crate::hal::{FrameLoop, FrameSource, LoopError, SimDelay, SimTrigger};
use crate::{InputStorage, Storage, CONFIG};
use eepnet_core::pipeline::{NoProbe, Stage, StageProbe};

/// What one measured frame gave.
#[derive(Debug, Clone, Copy)]
pub struct FrameRun {
    /// The frame's outcome.
    pub outcome: FrameOutcome,
    /// Peak stack of the whole frame (trigger wait included), bytes below the loop's caller.
    pub peak_stack_bytes: usize,
    /// Peak stack of each stage ([`STAGES`] order), bytes below the stage's caller, the most
    /// over its entries (0 for a stage that did not run).
    pub stage_stack_bytes: [usize; STAGES.len()],
    /// Allocator calls on the frame's thread during the frame (must be 0).
    pub heap_allocations: u64,
    /// Allocator calls during each stage ([`STAGES`] order), over all its entries.
    pub stage_allocations: [u64; STAGES.len()],
    /// Trigger polls and simulated time the loop slept, nanoseconds.
    pub trigger_reads: u64,
    /// Simulated time slept waiting for the trigger, nanoseconds.
    pub slept_ns: u64,
}

/// A source handing out the same recorded frame every time.
#[derive(Debug)]
pub struct RecordedSource<'a> {
    /// The image's input buffers.
    pub inputs: &'a InputStorage,
    /// The frame's scalars.
    pub meta: RecordMeta,
}

impl FrameSource for RecordedSource<'_> {
    type Error = Infallible;
    fn inputs(&mut self) -> Result<FrameInputs<'_>, Infallible> {
        Ok(self.meta.inputs(self.inputs))
    }
}

/// Paints before each stage and reads the mark after (keeping the most of a stage entered more
/// than once); counts allocator calls per stage.
#[derive(Debug, Default)]
struct StageMeter {
    painted: Option<Painted>,
    alloc0: u64,
    stack: [usize; STAGES.len()],
    allocs: [u64; STAGES.len()],
}

impl StageProbe for StageMeter {
    fn enter(&mut self, _stage: Stage) {
        self.painted = Some(paint());
        self.alloc0 = thread_calls();
    }
    fn exit(&mut self, stage: Stage) {
        let a = thread_calls() - self.alloc0;
        let i = slot(stage);
        if let Some(p) = &self.painted {
            self.stack[i] = self.stack[i].max(used_since(p));
        }
        self.allocs[i] += a;
    }
}

type Loop = FrameLoop<SimTrigger, SimDelay>;

fn new_loop() -> Loop {
    // A trigger every 100 polls of 100 us (a 10 ms period), high for 10 polls.
    FrameLoop::new(SimTrigger::new(100, 10), SimDelay::new(), 100, 1_000)
}

/// Runs the frame `meta` describes twice on a painted thread: once whole (peak stack,
/// allocations), once with a probe around each stage (per-stage stack and allocations).
pub fn measure_frame(
    storage: &'static Mutex<Storage>,
    inputs: &'static Mutex<InputStorage>,
    meta: RecordMeta,
) -> Result<FrameRun, String> {
    run_on_painted_thread(move || {
        let mut ws_guard = storage.lock().map_err(|_| "workspace lock poisoned")?;
        let in_guard = inputs.lock().map_err(|_| "input lock poisoned")?;
        let registrar = Registrar::new(CONFIG).map_err(|e| e.to_string())?;
        let mut ws = ws_guard.workspace(&CONFIG).map_err(|e| e.to_string())?;
        let mut source = RecordedSource {
            inputs: &in_guard,
            meta,
        };
        let mut lp = new_loop();
        let loop_err = |e: LoopError<Infallible, Infallible>| format!("frame loop: {e:?}");

        let a0 = thread_calls();
        let painted = paint();
        let outcome = lp.step(&registrar, &mut ws, &mut source, &mut NoProbe);
        let peak = used_since(&painted);
        let heap_allocations = thread_calls() - a0;
        let outcome = outcome.map_err(loop_err)?;

        let mut meter = StageMeter::default();
        let again = lp
            .step(&registrar, &mut ws, &mut source, &mut meter)
            .map_err(loop_err)?;
        if again != outcome {
            return Err("the frame gave a different outcome the second time".into());
        }
        let (trigger, delay) = lp.into_parts();
        Ok(FrameRun {
            outcome,
            peak_stack_bytes: peak,
            stage_stack_bytes: meter.stack,
            heap_allocations,
            stage_allocations: meter.allocs,
            trigger_reads: trigger.reads(),
            slept_ns: delay.elapsed_ns(),
        })
    })
}

/// Runs the frame once on the current thread with no probe and nothing measured (the process
/// callgrind counts).
pub fn run_frame_plain(
    storage: &'static Mutex<Storage>,
    inputs: &'static Mutex<InputStorage>,
    meta: RecordMeta,
) -> Result<FrameOutcome, String> {
    let mut ws_guard = storage.lock().map_err(|_| "workspace lock poisoned")?;
    let in_guard = inputs.lock().map_err(|_| "input lock poisoned")?;
    let registrar = Registrar::new(CONFIG).map_err(|e| e.to_string())?;
    let mut ws = ws_guard.workspace(&CONFIG).map_err(|e| e.to_string())?;
    let mut source = RecordedSource {
        inputs: &in_guard,
        meta,
    };
    new_loop()
        .step(&registrar, &mut ws, &mut source, &mut NoProbe)
        .map_err(|e| format!("frame loop: {e:?}"))
}
