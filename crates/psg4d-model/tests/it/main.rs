//! The model tests, one binary: parity with PyTorch fixtures, the relation
//! model, the tracker on simulated scenes.

mod calibrate;
mod cloud;
mod configs;
mod parity;
mod relation;
mod stream;
mod suite;
mod tracker_sim;
