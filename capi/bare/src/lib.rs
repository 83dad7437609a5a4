//! The bare-metal build of the C ABI. This crate holds nothing: it exists so that `eepnet-capi`
//! is built without `std` (`default-features = false`: `#![no_std]`, its own panic handler
//! calling C's `abort()`) under `panic = "abort"`, in a workspace of its own where no other
//! crate's features unify in. The artifact to link is that dependency's static library,
//! `libeepnet_capi-*.a` under `target/<profile>/deps/` (cargo names it in its
//! `--message-format=json` artifact messages), with the same header `capi/include/eepnet.h`.
#![no_std]
