//! One colour per robot, the same in the report, the recording's scene and the live page, so
//! that "the red robot" means robot 0 everywhere.

/// Robot colours by id (cycling after 8).
pub const ROBOT_COLOURS: [&str; 8] = [
    "#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf",
];

/// Robot `id`'s colour as `#rrggbb`.
pub fn hex(id: u32) -> &'static str {
    ROBOT_COLOURS[id as usize % ROBOT_COLOURS.len()]
}

/// Robot `id`'s colour as red, green, blue in 0–255.
pub fn rgb(id: u32) -> [u8; 3] {
    let h = hex(id);
    let byte = |i: usize| u8::from_str_radix(&h[i..i + 2], 16).unwrap_or(0);
    [byte(1), byte(3), byte(5)]
}

#[cfg(test)]
mod tests {
    #[test]
    fn colours_decode_and_cycle() {
        assert_eq!(super::rgb(0), [0xd6, 0x27, 0x28]);
        assert_eq!(super::rgb(9), super::rgb(1));
    }
}
