//! The walk simulator (work in progress).
