//! A frame through the core on the host: the CNN, the heap-backed workspace, one frame
//! registered, a recording calibrated, the oracle features, and the firmware simulator's
//! recordings.

pub mod calibrate;
pub mod frontend_run;
pub mod network;
pub mod oracle;
pub mod record;
pub mod register;
pub mod workspace;
