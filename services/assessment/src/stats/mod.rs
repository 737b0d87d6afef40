//! Study statistics over scores (SPEC §3): being written.
