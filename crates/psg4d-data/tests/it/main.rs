//! The data tests, one binary: bad input to every reader, and the
//! published layouts read back.

mod bad_input;
mod layouts;
mod ros;
