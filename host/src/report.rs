//! Text shown to people: poses as matrices.

use eepnet_core::Pose;

/// A pose as three indented rows `[R | t]` (rotation to 5 decimals, translation in metres to 4).
pub fn fmt_pose(p: &Pose) -> String {
    let m = p.to_row_major_4x4();
    (0..3)
        .map(|r| {
            format!(
                "  [{:9.5} {:9.5} {:9.5} | {:9.4}]",
                m[4 * r],
                m[4 * r + 1],
                m[4 * r + 2],
                m[4 * r + 3]
            )
        })
        .collect::<Vec<_>>()
        .join("\n")
}
