//! The marker id → robot id map of `--markers`.

/// Parses `--markers 17=0,18=1` (marker=robot pairs). Empty: every marker is its own robot.
pub fn parse_map(text: &str) -> Result<Vec<(u32, u32)>, String> {
    text.split(',')
        .filter(|p| !p.trim().is_empty())
        .map(|pair| {
            let (m, r) = pair
                .split_once('=')
                .ok_or_else(|| format!("`{pair}`: expected MARKER=ROBOT"))?;
            let parse = |x: &str| {
                x.trim()
                    .parse::<u32>()
                    .map_err(|_| format!("`{pair}`: `{x}` is not a number"))
            };
            Ok((parse(m)?, parse(r)?))
        })
        .collect()
}
