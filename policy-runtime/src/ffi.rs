//! The C ABI (see `include/vibe_policy.h`).
