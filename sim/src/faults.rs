//! Faults the simulated robots inject on request (`lab arena --fault ROBOT:KIND=WHEN[:X]`), each
//! once: drop the connection, stall M ms, corrupt the reply, block the wheels for M ms; and the
//! ways a robot is lost: power off (wheels stop, radio dead), lose the radio while the wheels
//! keep their last speeds (the firmware has no watchdog), hide from the camera for M ms, or
//! report the battery at a raw value. WHEN is the robot's N-th command, or `@S`: S seconds after
//! the robot first moved (its first command with a wheel turning) — the same moment of the
//! plan however long the planning took, since gathering and the plan follow from there.

/// When a fault happens.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum When {
    /// At the robot's N-th command.
    Command(u64),
    /// At the first command this many seconds after the robot first moved.
    Moving(f64),
}

/// What to do with the current command's reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Answer normally.
    None,
    /// Drop the link.
    Drop,
    /// Wait this many ms, then answer.
    Stall(u64),
    /// Answer with a broken reply.
    Corrupt,
    /// Answer normally, but the wheels do not turn for this many ms (the robot is stuck
    /// against something): the link is fine, the robot falls behind its trajectory.
    Block(u64),
    /// The robot dies: wheels stopped, no answer ever again, or for this many ms (it reboots,
    /// wheels still, and answers again).
    PowerOff(Option<u64>),
    /// The radio dies: no answer ever again, the wheels keep turning.
    LinkDown,
    /// Answer normally; the camera does not see the robot for this many ms.
    Hide(u64),
    /// Answer normally; the battery reads this from now on.
    Battery(u16),
}

/// One robot's faults.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Fault {
    planned: Vec<(When, Action, bool)>,
    commands: u64,
    moving_since_ns: Option<u64>,
}

impl Fault {
    /// Counts a command (`turning`: a wheel is asked to turn) at monotonic `now_ns` and says
    /// what to do with it.
    pub fn next_command(&mut self, now_ns: u64, turning: bool) -> Action {
        self.commands += 1;
        if turning && self.moving_since_ns.is_none() {
            self.moving_since_ns = Some(now_ns);
        }
        let (n, moving) = (self.commands, self.moving_since_ns);
        for (when, action, done) in &mut self.planned {
            let due = match *when {
                When::Command(k) => k == n,
                When::Moving(s) => {
                    moving.is_some_and(|t| now_ns.saturating_sub(t) as f64 * 1e-9 >= s)
                }
            };
            if due && !*done {
                *done = true;
                return *action;
            }
        }
        Action::None
    }
}

/// Parses `--fault` values: `1:drop-after=40`, `2:stall=30:500`, `0:corrupt=25`,
/// `3:block=200:2000`, `1:power-off=@30`, `1:power-off=@30:4000`, `2:link-down=600`,
/// `0:hide=@30:3000`,
/// `3:battery=@30:2700`.
pub fn parse(specs: &[String], robots: usize) -> Result<Vec<Fault>, String> {
    let mut out = vec![Fault::default(); robots];
    for spec in specs {
        let bad = || {
            format!(
                "--fault {spec}: expected ROBOT:drop-after=WHEN, ROBOT:stall=WHEN:MS, \
                 ROBOT:corrupt=WHEN, ROBOT:block=WHEN:MS, ROBOT:power-off=WHEN[:MS], \
                 ROBOT:link-down=WHEN, ROBOT:hide=WHEN:MS or ROBOT:battery=WHEN:RAW (WHEN: the \
                 robot's N-th command, or @S seconds after it first moved)"
            )
        };
        let (robot, rest) = spec.split_once(':').ok_or_else(bad)?;
        let robot: usize = robot.parse().map_err(|_| bad())?;
        let f = out
            .get_mut(robot)
            .ok_or_else(|| format!("--fault {spec}: no robot {robot}"))?;
        let (kind, value) = rest.split_once('=').ok_or_else(bad)?;
        let mut parts = value.split(':');
        let when = match parts.next().ok_or_else(bad)? {
            s if s.starts_with('@') => {
                let secs: f64 = s[1..].parse().map_err(|_| bad())?;
                if !(secs.is_finite() && secs >= 0.0) {
                    return Err(bad());
                }
                When::Moving(secs)
            }
            s => When::Command(s.parse().map_err(|_| bad())?),
        };
        let nums: Vec<u64> = parts
            .map(|x| x.parse().map_err(|_| bad()))
            .collect::<Result<_, _>>()?;
        let action = match (kind, &nums[..]) {
            ("drop-after", []) => Action::Drop,
            ("stall", [ms]) => Action::Stall(*ms),
            ("corrupt", []) => Action::Corrupt,
            ("block", [ms]) => Action::Block(*ms),
            ("power-off", []) => Action::PowerOff(None),
            ("power-off", [ms]) => Action::PowerOff(Some(*ms)),
            ("link-down", []) => Action::LinkDown,
            ("hide", [ms]) => Action::Hide(*ms),
            ("battery", [raw]) => Action::Battery(u16::try_from(*raw).map_err(|_| bad())?),
            _ => return Err(bad()),
        };
        f.planned.push((when, action, false));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ways_to_lose_a_robot_parse_and_happen_once_at_their_command() {
        let f = parse(
            &[
                "0:power-off=3".into(),
                "1:link-down=2".into(),
                "2:hide=1:3000".into(),
                "3:battery=2:2700".into(),
                "3:power-off=3:4000".into(),
            ],
            4,
        )
        .unwrap();
        let actions = |mut f: Fault| (0..4).map(|_| f.next_command(0, false)).collect::<Vec<_>>();
        use Action::*;
        assert_eq!(
            actions(f[0].clone()),
            [None, None, PowerOff(Option::None), None]
        );
        assert_eq!(actions(f[1].clone()), [None, LinkDown, None, None]);
        assert_eq!(actions(f[2].clone()), [Hide(3000), None, None, None]);
        assert_eq!(
            actions(f[3].clone()),
            [None, Battery(2700), PowerOff(Some(4000)), None]
        );
        for bad in [
            "0:battery=2:70000",
            "0:hide=5",
            "0:power-off=1:2:3",
            "4:link-down=1",
            "0:power-off=@-1",
            "0:power-off=@x",
        ] {
            assert!(parse(&[bad.into()], 4).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_fault_at_seconds_counts_from_the_robots_first_move() {
        let mut f = parse(&["0:power-off=@2".into()], 1).unwrap().remove(0);
        const S: u64 = 1_000_000_000;
        // Held (wheels still) for 10 s while planning: nothing happens.
        for k in 0..10 {
            assert_eq!(f.next_command(k * S, false), Action::None);
        }
        // First moves at 10 s; 2 s later it powers off, once.
        assert_eq!(f.next_command(10 * S, true), Action::None);
        assert_eq!(f.next_command(11 * S, true), Action::None);
        assert_eq!(f.next_command(12 * S, true), Action::PowerOff(None));
        assert_eq!(f.next_command(13 * S, true), Action::None);
    }
}
