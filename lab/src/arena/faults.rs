//! Faults the simulated robots inject on request (`lab arena --fault ROBOT:KIND=N[:MS]`):
//! drop the connection after N commands, stall M ms after N commands, corrupt the reply to
//! command N, block the wheels for M ms after N commands. Each happens once.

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
        Action::None
    }
}

/// Parses `--fault` values: `1:drop-after=40`, `2:stall=30:500`, `0:corrupt=25`,
/// `3:block=200:2000`.
pub fn parse(specs: &[String], robots: usize) -> Result<Vec<Fault>, String> {
    let mut out = vec![Fault::default(); robots];
    for spec in specs {
        let bad = || {
            format!(
                "--fault {spec}: expected ROBOT:drop-after=N, ROBOT:stall=N:MS, ROBOT:corrupt=N \
                 or ROBOT:block=N:MS"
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
            _ => return Err(bad()),
        }
    }
    Ok(out)
}
