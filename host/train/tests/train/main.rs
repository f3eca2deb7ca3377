//! The trainer's and exporter's tests, one binary (each links burn and tract), one
//! module per theme.

mod buffer;
mod golden;
mod onboard;
mod train_tiny;
