//! Faults the simulated robots inject on request (`lab arena --fault ROBOT:KIND=N[:X]`), each
//! after the robot's N-th command, once: drop the connection, stall M ms, corrupt the reply,
//! block the wheels for M ms; and the ways a robot is lost: power off (wheels stop, radio dead),
//! lose the radio while the wheels keep their last speeds (the firmware has no watchdog), hide
//! from the camera for M ms, or report the battery at a raw value.

/// One robot's faults.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Fault {
    /// Drop the link after this many commands.
    pub drop_after: Option<u64>,
    /// Stall (ms) after this many commands.
    pub stall: Option<(u64, u64)>,
    /// Corrupt the reply to this command.
    pub corrupt_at: Option<u64>,
    /// Block the wheels (ms) after this many commands.
    pub block: Option<(u64, u64)>,
    /// Power off after this many commands.
    pub power_off: Option<u64>,
    /// The radio dies after this many commands; the wheels go on.
    pub link_down: Option<u64>,
    /// Invisible to the camera (ms) after this many commands.
    pub hide: Option<(u64, u64)>,
    /// Report this raw battery reading from this many commands on.
    pub battery: Option<(u64, u16)>,
    commands: u64,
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
    /// The robot dies: wheels stopped, no answer ever again.
    PowerOff,
    /// The radio dies: no answer ever again, the wheels keep turning.
    LinkDown,
    /// Answer normally; the camera does not see the robot for this many ms.
    Hide(u64),
    /// Answer normally; the battery reads this from now on.
    Battery(u16),
}

impl Fault {
    /// Counts a command and says what to do with it.
    pub fn next_command(&mut self) -> Action {
        self.commands += 1;
        let n = self.commands;
        if self.drop_after == Some(n) {
            return Action::Drop;
        }
        if let Some((at, ms)) = self.stall
            && at == n
        {
            return Action::Stall(ms);
        }
        if self.corrupt_at == Some(n) {
            return Action::Corrupt;
        }
        if let Some((at, ms)) = self.block
            && at == n
        {
            return Action::Block(ms);
        }
        if self.power_off == Some(n) {
            return Action::PowerOff;
        }
        if self.link_down == Some(n) {
            return Action::LinkDown;
        }
        if let Some((at, ms)) = self.hide
            && at == n
        {
            return Action::Hide(ms);
        }
        if let Some((at, raw)) = self.battery
            && at == n
        {
            return Action::Battery(raw);
        }
        Action::None
    }
}

/// Parses `--fault` values: `1:drop-after=40`, `2:stall=30:500`, `0:corrupt=25`,
/// `3:block=200:2000`, `1:power-off=600`, `2:link-down=600`, `0:hide=600:3000`,
/// `3:battery=600:2700`.
pub fn parse(specs: &[String], robots: usize) -> Result<Vec<Fault>, String> {
    let mut out = vec![Fault::default(); robots];
    for spec in specs {
        let bad = || {
            format!(
                "--fault {spec}: expected ROBOT:drop-after=N, ROBOT:stall=N:MS, ROBOT:corrupt=N, \
                 ROBOT:block=N:MS, ROBOT:power-off=N, ROBOT:link-down=N, ROBOT:hide=N:MS or \
                 ROBOT:battery=N:RAW (N: after the robot's N-th command)"
            )
        };
        let (robot, rest) = spec.split_once(':').ok_or_else(bad)?;
        let robot: usize = robot.parse().map_err(|_| bad())?;
        let f = out
            .get_mut(robot)
            .ok_or_else(|| format!("--fault {spec}: no robot {robot}"))?;
        let (kind, value) = rest.split_once('=').ok_or_else(bad)?;
        let nums: Vec<u64> = value
            .split(':')
            .map(|x| x.parse().map_err(|_| bad()))
            .collect::<Result<_, _>>()?;
        match (kind, &nums[..]) {
            ("drop-after", [n]) => f.drop_after = Some(*n),
            ("stall", [n, ms]) => f.stall = Some((*n, *ms)),
            ("corrupt", [n]) => f.corrupt_at = Some(*n),
            ("block", [n, ms]) => f.block = Some((*n, *ms)),
            ("power-off", [n]) => f.power_off = Some(*n),
            ("link-down", [n]) => f.link_down = Some(*n),
            ("hide", [n, ms]) => f.hide = Some((*n, *ms)),
            ("battery", [n, raw]) => {
                f.battery = Some((*n, u16::try_from(*raw).map_err(|_| bad())?));
            }
            _ => return Err(bad()),
        }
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
            ],
            4,
        )
        .unwrap();
        let actions = |mut f: Fault| (0..4).map(|_| f.next_command()).collect::<Vec<_>>();
        use Action::*;
        assert_eq!(actions(f[0]), [None, None, PowerOff, None]);
        assert_eq!(actions(f[1]), [None, LinkDown, None, None]);
        assert_eq!(actions(f[2]), [Hide(3000), None, None, None]);
        assert_eq!(actions(f[3]), [None, Battery(2700), None, None]);
        for bad in ["0:battery=2:70000", "0:hide=5", "0:power-off=1:2", "4:link-down=1"] {
            assert!(parse(&[bad.into()], 4).is_err(), "{bad}");
        }
    }
}
