//! The replay buffer's real heap use, measured by a counting allocator: a 1M-transition
//! Walker2d buffer (obs 17, action 6), created and filled to capacity, stays inside the
//! 200 MB budget, and filling it allocates nothing beyond what `new` reserved.
//!
//! The allocator is global to this test binary, so the file holds one test and counts
//! per thread (the harness's own allocations on other threads do not enter).
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use crossnorm::rl::buffer::ReplayBuffer;

struct Counting;

thread_local! {
    /// Bytes live on this thread, and the most that were live at once.
    static LIVE: Cell<usize> = const { Cell::new(0) };
    static PEAK: Cell<usize> = const { Cell::new(0) };
}

fn grow(bytes: usize) {
    // `try_with`: thread-local storage may already be gone while a thread exits.
    let _ = LIVE.try_with(|live| {
        let now = live.get() + bytes;
        live.set(now);
        let _ = PEAK.try_with(|peak| peak.set(peak.get().max(now)));
    });
}

fn shrink(bytes: usize) {
    let _ = LIVE.try_with(|live| live.set(live.get().saturating_sub(bytes)));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        grow(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        grow(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        shrink(layout.size());
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // Counted as the allocator sees it: the new block is live before the old one goes.
        grow(new_size);
        shrink(layout.size());
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

fn live() -> usize {
    LIVE.with(Cell::get)
}

fn peak() -> usize {
    PEAK.with(Cell::get)
}

#[test]
fn walker_buffer_of_one_million_transitions_fits_in_200_mb() {
    const BUDGET: usize = 200_000_000;
    let (obs_dim, action_dim, capacity) = (17, 6, 1_000_000);
    let obs = vec![0.5f32; obs_dim];
    let next_obs = vec![0.25f32; obs_dim];
    let action = vec![-0.5f32; action_dim];

    let before = live();
    PEAK.with(|p| p.set(before));
    let mut buffer = ReplayBuffer::new(obs_dim, action_dim, capacity);
    let after_new = live() - before;
    for i in 0..capacity {
        buffer.push(&obs, &action, i as f32, &next_obs, i % 1000 == 999);
    }
    let after_fill = live() - before;
    let peak = peak() - before;
    assert_eq!(buffer.len(), capacity);

    // What the rows need at the least: obs, next obs, action, reward and the done flag
    // as f32 each. Less than this measured would mean the counter missed the buffer.
    let payload = capacity * (2 * obs_dim + action_dim + 2) * std::mem::size_of::<f32>();
    assert!(
        after_fill >= payload,
        "measured {after_fill} bytes, below the {payload} bytes the rows need"
    );
    assert!(
        peak < BUDGET,
        "peak heap use {peak} bytes while filling, budget {BUDGET}"
    );
    assert_eq!(
        after_fill,
        after_new,
        "filling to capacity allocated {} bytes beyond what `new` reserved",
        after_fill as isize - after_new as isize
    );
    // Measured across the drop alone: the harness's output capture may allocate on
    // this thread after the assertions above.
    let before_drop = live();
    drop(buffer);
    assert_eq!(
        before_drop - live(),
        after_fill,
        "the buffer's memory is all returned on drop"
    );
    eprintln!("heap: {after_new} bytes after new, {after_fill} when full, peak {peak}");
}
