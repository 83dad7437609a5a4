//! A frame through the core on the host: the CNN, the heap-backed workspace, one frame
//! registered (timed per stage by a probe on the core's sequence, [`timing`]), a recording
//! calibrated, the oracle features, and the firmware simulator's recordings.

pub mod calibrate;
pub mod l2_tail;
pub mod network;
pub mod oracle;
pub mod record;
pub mod refine;
pub mod register;
pub mod timing;
pub mod workspace;
