//! The operator's commands on a running pipeline: `lab retire` (take a robot out of the escort,
//! or let it back) and `lab estop` (latch or clear the e-stop, or stop a fleet directly when no
//! driver runs).

use anyhow::{Result, bail};

/// Stops every robot of `fleet` directly (no driver): one line per robot, an error if any could
/// not be confirmed stopped.
fn stop_directly(fleet: &std::path::Path) -> Result<()> {
    let f = robot_driver::fleet::Fleet::load(fleet)?;
    robot_driver::stop::stop_and_report(&f, std::time::Duration::from_secs(1))
}

fn driver_runs(namespace: &str) -> Result<bool> {
    Ok(bus::ports::live_nodes(namespace)?
        .iter()
        .any(|n| n == "robot_driver"))
}

/// `lab retire`: asks the planner to retire robot `robot` (or, with `rejoin`, to let it back)
/// and waits up to `timeout` seconds for its answer on the plan.
pub fn retire(robot: u32, rejoin: bool, namespace: &str, timeout: f64) -> Result<()> {
    bus::ports::check_namespace(namespace)?;
    let bus = bus::Bus::new(namespace, "lab-retire")?;
    let plans = bus.plan_subscriber()?;
    let requests = bus.publisher::<bus::RetireRequest>(bus::Topic::Retire)?;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs_f64(timeout);
    let mut header = None;
    let mut last_sent: Option<std::time::Instant> = None;
    while std::time::Instant::now() < deadline {
        if let Some((h, _)) = plans.latest()? {
            header = Some(h);
        }
        if let Some(h) = &header {
            let running = h.state() == Ok(bus::PlanState::Running);
            // Retired, and then the planner stopped the escort (e.g. the robot's body is in
            // the others' way): the request was carried out, the run was not saved by it.
            if !running
                && !rejoin
                && last_sent.is_some()
                && h.assigned()
                    .iter()
                    .any(|a| a.robot_id == robot && a.retired != 0)
            {
                bail!(
                    "robot {robot} was retired, and then the planner stopped every robot (its log says why: e.g. the robot's body lies in the others' way)"
                );
            }
            if !running {
                bail!("no plan is running in namespace {namespace}: nothing to retire from");
            }
            let Some(a) = h.assigned().iter().find(|a| a.robot_id == robot) else {
                bail!("robot {robot} is not part of the running plan");
            };
            let cause = a.cause().map_or("unknown cause", bus::LossCause::word);
            // Asked for and done: the request was answered.
            let done = if rejoin {
                a.retired == 0
            } else {
                a.retired != 0
            };
            if done && last_sent.is_none() {
                if rejoin {
                    bail!("robot {robot} escorts: nothing to rejoin");
                }
                bail!("robot {robot} already left the escort ({cause})");
            }
            if rejoin && a.cause() != Ok(bus::LossCause::Operator) && !done {
                bail!(
                    "robot {robot} was lost ({cause}), not retired by an operator: it rejoins by itself once it is back"
                );
            }
            if done {
                if rejoin {
                    println!(
                        "robot {robot} rejoined at plan time {:.2} s: the others re-space to make room (see the planner's log)",
                        a.rejoined_t
                    );
                } else {
                    println!(
                        "robot {robot} retired at plan time {:.2} s: its tracker stops it; the planner re-spaces the others once it is confirmed stopped (see the planner's log)",
                        a.lost_t
                    );
                }
                return Ok(());
            }
            // Sent again every half second until the planner answers: a request sent before
            // its subscription connected is lost.
            if last_sent.is_none_or(|t| t.elapsed().as_secs_f64() >= 0.5) {
                requests.send(bus::RetireRequest {
                    robot_id: robot,
                    rejoin: u32::from(rejoin),
                    stamp_ns: bus::now_ns(),
                })?;
                last_sent = Some(std::time::Instant::now());
            }
        }
        if !bus.pause(std::time::Duration::from_millis(20)) {
            bail!("interrupted");
        }
    }
    match header {
        None => {
            bail!("no plan in namespace {namespace} (is `lab run` or `planner run` up?)")
        }
        Some(_) if rejoin => bail!(
            "robot {robot} did not rejoin within {timeout} s (the planner's log says why it waits)"
        ),
        Some(_) => bail!("the planner did not retire robot {robot} within {timeout} s"),
    }
}

/// `lab estop`: latches (or clears) the e-stop for the driver of `namespace`; with `fleet`, stops
/// the fleet's robots directly when no driver runs.
pub fn estop(clear: bool, namespace: &str, fleet: Option<&std::path::Path>) -> Result<()> {
    bus::ports::check_namespace(namespace)?;
    if let Some(fleet) = fleet
        && !driver_runs(namespace)?
    {
        // The driver is gone but its robots may still be moving (the firmware keeps its last
        // speeds): nobody to latch for, so stop them ourselves, at once.
        eprintln!(
            "lab: no robot_driver runs in namespace {namespace}: stopping the robots of {} directly",
            fleet.display()
        );
        stop_directly(fleet)?;
        println!("e-stop: every robot stopped directly (nothing latched: no driver runs)");
        return Ok(());
    }
    let bus = bus::Bus::new(namespace, "lab-estop")?;
    let publisher = bus.publisher::<bus::EStop>(bus::Topic::EStop)?;
    publisher.send(bus::EStop {
        latched: u32::from(!clear),
        _pad: 0,
        stamp_ns: bus::now_ns(),
    })?;
    // Stay until the driver has picked it up. The history lives with this publisher: a driver
    // that starts after this process has gone does not see the e-stop, so say when none runs.
    std::thread::sleep(std::time::Duration::from_millis(300));
    publisher.update_connections()?;
    if !driver_runs(namespace)? {
        if let Some(fleet) = fleet {
            // It died while we waited.
            drop(publisher);
            drop(bus);
            return stop_directly(fleet);
        }
        bail!(
            "no robot_driver runs in namespace {namespace}: the e-stop reached no robot (a \
             driver started later will not see it; `lab estop --fleet FLEET.toml` stops the \
             fleet's robots directly)"
        );
    }
    println!(
        "e-stop {}",
        if clear {
            "cleared"
        } else {
            "LATCHED: every robot stops until `lab estop --clear`"
        }
    );
    Ok(())
}
