//! The counting global allocator for the tests that prove a hot loop allocates nothing. A test
//! binary that declares `mod common;` gets it as its global allocator.

pub use vibe_shared::alloc_count::allocations_in;
use vibe_shared::alloc_count::CountingAllocator;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;
