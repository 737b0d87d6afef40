//! Study constants shared by every service (SPEC sections 1-3): each lives here once and is
//! imported wherever it is used.

/// Highest UE-FMA total score (upper-extremity Fugl-Meyer, 0-66); an able-bodied participant
/// scores it.
pub const MAX_UE_FMA: u32 = 66;

/// Highest UE-FMA arm-only subscore (0-42).
pub const MAX_UE_FMA_ARM: u32 = 42;

/// Upper edge of the analysed band in Hz (SPEC 3: `0 < f_k <= 4 Hz`); a task's resonance
/// must lie below it.
pub const MAX_RESONANCE_HZ: f64 = 4.0;

/// Window w_f of the validation study (chapter 2), the default (the stroke study used 0.6).
pub const DEFAULT_WINDOW_HZ: f64 = 0.4;

/// The four ball-in-bowl resonances of both studies, in Hz (bowl heights 0.995, 0.249,
/// 0.111, 0.04 m); energy@frequency is reported at each.
pub const RESONANCES_HZ: [f64; 4] = [0.5, 1.0, 1.5, 2.5];
