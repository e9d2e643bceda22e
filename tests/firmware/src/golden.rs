//! Golden case format (shared with the host test).
