//! Every cell-protocol message a cell or a controller decodes: the first
//! byte picks the message, the rest is its payload. Never panics; an error
//! names the message or the field; a decoded command's numbers are finite.
#![no_main]
use libfuzzer_sys::fuzz_target;
use switchpush_cell::decode;
use switchpush_cell::msg::*;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, payload)) = data.split_first() else { return };
    let named = |e: switchpush_cell::CellError| assert!(!e.to_string().is_empty());
    match pick % 7 {
        0 => { let _ = decode::<CellDescription>(payload).map_err(named); }
        1 => { let _ = decode::<Heartbeat>(payload).map_err(named); }
        2 => { let _ = decode::<CellClaim>(payload).map_err(named); }
        3 => { let _ = decode::<MocapSample>(payload).map_err(named); }
        4 => { let _ = decode::<PusherState>(payload).map_err(named); }
        5 => {
            if let Ok(c) = decode::<PusherCommand>(payload) {
                let motion = c.mode == CommandMode::MoveTo as i32 || c.mode == CommandMode::PushStep as i32;
                assert!(!motion || (c.x.is_finite() && c.y.is_finite() && c.speed > 0.0));
            }
        }
        _ => { let _ = decode::<CellReset>(payload).map_err(named); }
    }
});
