//! The channels of each task's recordings, in order, with their units (device.proto). Every
//! recording starts with the same nine (`t`, position, the participant's force, the rendered
//! haptic force) and ends with `score`, `lifted`, `green`; the task's own channels sit between.

/// Channels of a ball-in-bowl recording, in order, with their units (device.proto).
/// `fx`, `fy`, `fz` are the participant's forces, what the load cell measures; `target_x`,
/// `target_y` the visible target nearest the bowl; `score` cumulative; masks are 0 or 1;
/// `green` is 1 while a moving ball is green (always 0 with a still ball, which is not in
/// play: the standard method then keeps every lifted sample).
pub const CHANNELS: [(&str, &str); 19] = [
    ("t", "s"),
    ("x", "m"),
    ("y", "m"),
    ("z", "m"),
    ("fx", "N"),
    ("fy", "N"),
    ("fz", "N"),
    ("haptic_fx", "N"),
    ("haptic_fy", "N"),
    ("ball_theta_x", "rad"),
    ("ball_theta_y", "rad"),
    ("ball_omega_x", "rad/s"),
    ("ball_omega_y", "rad/s"),
    ("ball_energy", "J"),
    ("target_x", "m"),
    ("target_y", "m"),
    ("score", "1"),
    ("lifted", "1"),
    ("green", "1"),
];

/// Nail-and-hammer channels: the common ones, the active nail (angle, head position, hits
/// on it, nails completed), then score (total hits), lifted, and green (always 0: no ball).
pub const NAIL_CHANNELS: [(&str, &str); 17] = [
    ("t", "s"),
    ("x", "m"),
    ("y", "m"),
    ("z", "m"),
    ("fx", "N"),
    ("fy", "N"),
    ("fz", "N"),
    ("haptic_fx", "N"),
    ("haptic_fy", "N"),
    ("nail_angle_deg", "deg"),
    ("nail_head_x", "m"),
    ("nail_head_y", "m"),
    ("nail_hits", "1"),
    ("nails_done", "1"),
    ("score", "1"),
    ("lifted", "1"),
    ("green", "1"),
];

/// Open-loop channels: the common ones, the effort number (1-3), score (0), lifted, green (0).
pub const OPEN_LOOP_CHANNELS: [(&str, &str); 13] = [
    ("t", "s"),
    ("x", "m"),
    ("y", "m"),
    ("z", "m"),
    ("fx", "N"),
    ("fy", "N"),
    ("fz", "N"),
    ("haptic_fx", "N"),
    ("haptic_fy", "N"),
    ("effort", "1"),
    ("score", "1"),
    ("lifted", "1"),
    ("green", "1"),
];

/// Object-hit channels: the tested hand's common ones, the other hand's position, force and
/// pulse, the balls on screen and released so far, hits by each hand and misses, then score
/// (all hits), lifted, green (0).
pub const OBJECT_HIT_CHANNELS: [(&str, &str); 23] = [
    ("t", "s"),
    ("x", "m"),
    ("y", "m"),
    ("z", "m"),
    ("fx", "N"),
    ("fy", "N"),
    ("fz", "N"),
    ("haptic_fx", "N"),
    ("haptic_fy", "N"),
    ("other_x", "m"),
    ("other_y", "m"),
    ("other_fx", "N"),
    ("other_fy", "N"),
    ("other_haptic_fx", "N"),
    ("other_haptic_fy", "N"),
    ("balls_on_screen", "1"),
    ("balls_released", "1"),
    ("hits", "1"),
    ("other_hits", "1"),
    ("misses", "1"),
    ("score", "1"),
    ("lifted", "1"),
    ("green", "1"),
];
