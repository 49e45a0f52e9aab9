//! The model tests, one binary: parity with PyTorch fixtures, the relation
//! model, the tracker on simulated scenes.

mod calibrate;
mod configs;
mod parity;
mod points;
mod relation;
mod stream;
mod tracker_sim;
