//! Networks and what makes them valid; no file format and no inference (see [`crate::pgm`]).

pub mod augmented;
pub mod clg;
pub mod evidence;
pub mod expression;
pub mod factor;
pub mod markov;
pub mod network;
pub mod random;
