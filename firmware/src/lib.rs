//! Hestia onboard program (see README).
