//! The lander's RAM footprint besides the caller's scratch: the `Lander` object itself (queues,
//! deframer, the survey's encoder state, the path store). It lives wherever the firmware puts it
//! (stack or a static); this keeps it bounded.

use lander::Lander;

/// Budget for the lander object on the Cortex-M4F, bytes.
const LANDER_BUDGET_BYTES: usize = 48 * 1024;

#[test]
fn lander_object_fits_its_ram_budget() {
    let size = core::mem::size_of::<Lander<'static>>();
    println!("size_of::<Lander>() = {size} bytes");
    println!(
        "outbox {} B, downlink {} B, survey run {} B, path run {} B",
        core::mem::size_of::<lander::outbox::Outbox>(),
        core::mem::size_of::<lander::downlink::Downlink>(),
        core::mem::size_of::<lander::survey::SurveyRun>(),
        core::mem::size_of::<lander::path::PathRun>(),
    );
    assert!(size <= LANDER_BUDGET_BYTES, "{size} bytes");
}
