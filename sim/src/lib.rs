//! Hestia host simulator (see README).
