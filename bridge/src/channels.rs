//! The channels a bridge forwards, as the command line names them (`poses,camera:1,plan,guard,
//! estop,link,retire,images,commands:0-3`), and their Zenoh key expressions: the bus service name with the
//! host's namespace replaced by `perimeter/<lab>`, so that hosts with different local
//! namespaces meet on the same keys (`perimeter/lab1/robots/3/command`).

use bus::Topic;

/// One forwarded channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// Pose frames from the camera bridge (or the merge of several cameras).
    Poses,
    /// One camera's pose frames, for `camera_bridge merge` on the control host.
    Camera(u32),
    /// The plan (history 1).
    Plan,
    /// The plan's guard profile (history 1).
    Guard,
    /// The latched e-stop (history 1).
    EStop,
    /// The driver's link status.
    Link,
    /// Operators' retire requests.
    Retire,
    /// Camera images (the newest only: a detector skips to the present).
    Images,
    /// One robot's wheel commands.
    Command(u32),
}

impl Channel {
    /// Its bus topic.
    pub fn topic(self) -> Topic {
        match self {
            Channel::Poses => Topic::Poses,
            Channel::Camera(n) => Topic::CameraPoses(n),
            Channel::Plan => Topic::Plan,
            Channel::Guard => Topic::Guard,
            Channel::EStop => Topic::EStop,
            Channel::Link => Topic::Link,
            Channel::Retire => Topic::Retire,
            Channel::Images => Topic::Images,
            Channel::Command(id) => Topic::Command(id),
        }
    }

    /// Its key expression for lab `lab`.
    pub fn key(self, lab: &str) -> String {
        self.topic().name(&format!("perimeter/{lab}"))
    }

    /// Whether a late joiner gets the last sample (the bus keeps history 1 for these).
    pub fn keeps_last(self) -> bool {
        matches!(self, Channel::Plan | Channel::Guard | Channel::EStop)
    }
}

/// Parses a comma-separated list: `poses`, `camera:N`, `images`, `plan`, `guard`, `estop`, `link`, `retire`,
/// `commands:A-B` or `commands:A,B` (robot ids; `commands:0-3,7` is not allowed — one range or
/// one id per `commands:` item, repeat the item for more).
pub fn parse(list: &str) -> Result<Vec<Channel>, String> {
    let mut out = Vec::new();
    for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let channel = match item {
            "poses" => vec![Channel::Poses],
            "plan" => vec![Channel::Plan],
            "guard" => vec![Channel::Guard],
            "estop" => vec![Channel::EStop],
            "link" => vec![Channel::Link],
            "retire" => vec![Channel::Retire],
            "images" => vec![Channel::Images],
            _ if item.starts_with("camera:") => vec![Channel::Camera(
                item["camera:".len()..]
                    .trim()
                    .parse()
                    .ok()
                    .filter(|&n| n <= bus::MAX_CAMERA)
                    .ok_or_else(|| {
                        format!(
                            "{item:?}: expected camera:N (a camera number, 0 to {})",
                            bus::MAX_CAMERA
                        )
                    })?,
            )],
            _ => match item.strip_prefix("commands:") {
                Some(ids) => robots(ids)
                    .ok_or_else(|| {
                        format!("{item:?}: expected commands:ID or commands:FIRST-LAST (robot ids)")
                    })?
                    .map(Channel::Command)
                    .collect(),
                None => {
                    return Err(format!(
                        "unknown channel {item:?}: expected poses, camera:N, plan, guard, estop, link, retire, images or commands:FIRST-LAST"
                    ));
                }
            },
        };
        for c in channel {
            if out.contains(&c) {
                return Err(format!("channel {item:?} is listed twice"));
            }
            out.push(c);
        }
    }
    Ok(out)
}

fn robots(ids: &str) -> Option<std::ops::RangeInclusive<u32>> {
    let (a, b) = ids.split_once('-').unwrap_or((ids, ids));
    let (a, b) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
    (a <= b && (b as usize) < bus::MAX_ROBOTS).then_some(a..=b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_parse_to_channels_and_keys() {
        let c = parse("poses, plan,commands:2-4,estop").unwrap();
        assert_eq!(
            c,
            [
                Channel::Poses,
                Channel::Plan,
                Channel::Command(2),
                Channel::Command(3),
                Channel::Command(4),
                Channel::EStop
            ]
        );
        assert_eq!(
            Channel::Command(3).key("lab1"),
            "perimeter/lab1/robots/3/command"
        );
        assert_eq!(Channel::Poses.key("lab1"), "perimeter/lab1/poses");
        assert!(Channel::Plan.keeps_last() && !Channel::Poses.keeps_last());
        assert_eq!(parse("commands:5").unwrap(), [Channel::Command(5)]);
        assert_eq!(
            parse("camera:1,poses").unwrap(),
            [Channel::Camera(1), Channel::Poses]
        );
        assert_eq!(
            Channel::Camera(1).key("lab1"),
            "perimeter/lab1/cameras/1/poses"
        );
        for bad in [
            "pose",
            "commands:",
            "commands:4-2",
            "commands:0-99",
            "plan,plan",
            "camera:",
            "camera:x",
            "camera:99",
            "camera:1,camera:1",
        ] {
            assert!(parse(bad).is_err(), "{bad}");
        }
    }
}
