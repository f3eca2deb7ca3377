//! Hestia trainer (see README).
