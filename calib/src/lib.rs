//! vibe-calib (being written)
