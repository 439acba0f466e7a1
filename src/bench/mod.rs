//! `asterism bench …`: measurements that print tables and write JSON.

pub mod fleet;
