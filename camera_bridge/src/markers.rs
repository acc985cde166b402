//! The marker id → robot id map of `--markers`, with each tag's own height where it differs.

/// Marker → robot pairs.
pub type Map = Vec<(u32, u32)>;
/// Marker → tag height (m), for the markers given one.
pub type Heights = Vec<(u32, f64)>;

/// Parses `--markers 17=0,18=1@0.048` (marker=robot pairs, `@H`: that tag is H metres above the
/// floor). Empty: every marker is its own robot. Returns the map and the heights given.
pub fn parse(text: &str) -> Result<(Map, Heights), String> {
    let mut map = Vec::new();
    let mut heights = Vec::new();
    for pair in text.split(',').filter(|p| !p.trim().is_empty()) {
        let (m, rest) = pair
            .split_once('=')
            .ok_or_else(|| format!("`{pair}`: expected MARKER=ROBOT or MARKER=ROBOT@HEIGHT"))?;
        let (r, h) = match rest.split_once('@') {
            Some((r, h)) => (r, Some(h)),
            None => (rest, None),
        };
        let parse = |x: &str| {
            x.trim()
                .parse::<u32>()
                .map_err(|_| format!("`{pair}`: `{x}` is not a number"))
        };
        let marker = parse(m)?;
        if map.iter().any(|(k, _)| *k == marker) {
            return Err(format!("`{pair}`: marker {marker} is listed twice"));
        }
        map.push((marker, parse(r)?));
        if let Some(h) = h {
            let h = h
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|h| h.is_finite() && (0.0..1.0).contains(h))
                .ok_or_else(|| {
                    format!("`{pair}`: the tag's height `{h}` must be metres, from 0 to under 1")
                })?;
            heights.push((marker, h));
        }
    }
    Ok((map, heights))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_with_heights_parse_and_bad_ones_say_why() {
        assert_eq!(
            parse("17=0, 18=1@0.048").unwrap(),
            (vec![(17, 0), (18, 1)], vec![(18, 0.048)])
        );
        assert_eq!(parse("").unwrap(), (vec![], vec![]));
        for (text, says) in [
            ("17", "expected MARKER=ROBOT"),
            ("17=x", "not a number"),
            ("17=0@48", "metres"),
            ("17=0@-0.1", "metres"),
            ("17=0,17=1", "twice"),
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.contains(says), "{text}: {e}");
        }
    }
}
