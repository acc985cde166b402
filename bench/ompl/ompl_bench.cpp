// OMPL's control planners on a Perimeter scenario: the same problem our planner solves, posed
// through libperimeter_ffi (the planner's own scenario parser, validity checker and goal).
//
//   ompl_bench SCENARIO.toml PLANNER SEED TIME_LIMIT
//
// PLANNER is rrt, sst or kpiece. Prints one CSV line:
//   scenario,planner,seed,solved,time_s,tree_size,validity_checks,nearest_m
// (nearest_m: how far the tree's closest vertex stays from the goal.)
//
// The problem as OMPL poses it: the state is (q, q̇) in the parameter bounds × [−v_max, v_max];
// a control is a constant acceleration in [−u_max, u_max], applied for 1–10 propagation steps of
// 0.1 × the shortest time to full rate (min_j v_max_j / u_max_j), integrated in closed form. A
// state is valid when its rates are within v_max, the boundary's speed bound within (1 − ε) v
// and the configuration free (margin, enclosure, turning radius) — checked at every propagation
// step, not along it (OMPL's control planners' convention; our planner checks whole motions).
// The goal is the scenario's goal with the velocity left free (ours must stop there).
// Both are easier than the problem our planner solves.

#include <ompl/base/ProjectionEvaluator.h>
#include <ompl/base/goals/GoalRegion.h>
#include <ompl/base/spaces/RealVectorStateSpace.h>
#include <ompl/control/SpaceInformation.h>
#include <ompl/control/planners/kpiece/KPIECE1.h>
#include <ompl/control/planners/rrt/RRT.h>
#include <ompl/control/planners/sst/SST.h>
#include <ompl/control/spaces/RealVectorControlSpace.h>
#include <ompl/util/Console.h>
#include <ompl/util/RandomNumbers.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <memory>
#include <string>
#include <vector>

extern "C" {
struct Handle;
Handle *pmt_load(const char *path, char *error, size_t len);
void pmt_free(Handle *h);
size_t pmt_dof(const Handle *h);
void pmt_limits(const Handle *h, double *out);
void pmt_arena(const Handle *h, double *out);
bool pmt_state_valid(Handle *h, const double *q, const double *qd);
double pmt_goal_gap(const Handle *h, const double *q);
void pmt_centroid(const Handle *h, const double *q, double *out);
unsigned long long pmt_checks(const Handle *h);
}

namespace ob = ompl::base;
namespace oc = ompl::control;

namespace {

const double *values(const ob::State *s) {
    return s->as<ob::RealVectorStateSpace::StateType>()->values;
}

// KPIECE1's projection: the region's centroid, cells 1/20 of the arena.
class CentroidProjection : public ob::ProjectionEvaluator {
public:
    CentroidProjection(const ob::StateSpace *space, Handle *h, double cell)
        : ob::ProjectionEvaluator(space), h_(h), cell_(cell) {}
    unsigned int getDimension() const override { return 2; }
    void defaultCellSizes() override { cellSizes_ = {cell_, cell_}; }
    void project(const ob::State *state, Eigen::Ref<Eigen::VectorXd> projection) const override {
        double c[2];
        pmt_centroid(h_, values(state), c);
        projection[0] = c[0];
        projection[1] = c[1];
    }

private:
    Handle *h_;
    double cell_;
};

// The scenario's goal; it remembers when a planner first reached it, because SST (an anytime
// planner) only hands its solution to the problem definition when its time is up.
class Goal : public ob::GoalRegion {
public:
    Goal(const ob::SpaceInformationPtr &si, Handle *h) : ob::GoalRegion(si), h_(h) {
        // isSatisfied is distanceGoal < threshold, and a state in the goal has distance 0.
        setThreshold(1e-12);
    }
    double distanceGoal(const ob::State *st) const override { return pmt_goal_gap(h_, values(st)); }
    bool isSatisfied(const ob::State *st, double *distance) const override {
        const bool yes = ob::GoalRegion::isSatisfied(st, distance);
        if (yes && !reached_) {
            reached_ = true;
            at_ = std::chrono::steady_clock::now();
        }
        return yes;
    }
    bool reached() const { return reached_; }
    std::chrono::steady_clock::time_point at() const { return at_; }

private:
    Handle *h_;
    mutable bool reached_ = false;
    mutable std::chrono::steady_clock::time_point at_;
};

}  // namespace

int main(int argc, char **argv) {
    if (argc != 5) {
        std::fprintf(stderr, "usage: %s SCENARIO.toml rrt|sst|kpiece SEED TIME_LIMIT_S\n", argv[0]);
        return 2;
    }
    const std::string name = argv[2];
    const unsigned long seed = std::strtoul(argv[3], nullptr, 10);
    const double limit = std::atof(argv[4]);
    if (name != "rrt" && name != "sst" && name != "kpiece") {
        std::fprintf(stderr, "unknown planner %s: expected rrt, sst or kpiece\n", name.c_str());
        return 2;
    }
    if (!(limit > 0.0)) {
        std::fprintf(stderr, "the time limit must be a positive number of seconds\n");
        return 2;
    }
    char error[1024] = {0};
    Handle *h = pmt_load(argv[1], error, sizeof error);
    if (!h) {
        std::fprintf(stderr, "%s\n", error);
        return 1;
    }
    ompl::msg::setLogLevel(ompl::msg::LOG_NONE);
    ompl::RNG::setSeed(seed + 1);  // OMPL refuses seed 0

    const unsigned dof = pmt_dof(h);
    std::vector<double> lim(5 * dof);
    pmt_limits(h, lim.data());
    const double *lo = &lim[0], *hi = &lim[dof], *vmax = &lim[2 * dof], *umax = &lim[3 * dof],
                 *start = &lim[4 * dof];
    double arena[4];
    pmt_arena(h, arena);

    auto space = std::make_shared<ob::RealVectorStateSpace>(2 * dof);
    ob::RealVectorBounds bounds(2 * dof);
    double ramp = std::numeric_limits<double>::infinity();
    for (unsigned j = 0; j < dof; ++j) {
        // A fixed parameter still needs a non-empty interval.
        bounds.setLow(j, lo[j]);
        bounds.setHigh(j, std::max(hi[j], lo[j] + 1e-9));
        bounds.setLow(dof + j, -vmax[j] - 1e-9);
        bounds.setHigh(dof + j, vmax[j] + 1e-9);
        if (umax[j] > 0.0 && vmax[j] > 0.0) ramp = std::min(ramp, vmax[j] / umax[j]);
    }
    space->setBounds(bounds);
    const double cell = std::max(arena[2] - arena[0], arena[3] - arena[1]) / 20.0;
    space->registerDefaultProjection(std::make_shared<CentroidProjection>(space.get(), h, cell));

    auto controls = std::make_shared<oc::RealVectorControlSpace>(space, dof);
    ob::RealVectorBounds cb(dof);
    for (unsigned j = 0; j < dof; ++j) {
        cb.setLow(j, -umax[j]);
        cb.setHigh(j, std::max(umax[j], -umax[j] + 1e-12));
    }
    controls->setBounds(cb);

    auto si = std::make_shared<oc::SpaceInformation>(space, controls);
    si->setStateValidityChecker([h, dof](const ob::State *s) {
        const double *x = values(s);
        return pmt_state_valid(h, x, x + dof);
    });
    si->setStatePropagator([dof](const ob::State *from, const oc::Control *c, double t, ob::State *to) {
        const double *x = values(from);
        const double *u = c->as<oc::RealVectorControlSpace::ControlType>()->values;
        double *y = to->as<ob::RealVectorStateSpace::StateType>()->values;
        for (unsigned j = 0; j < dof; ++j) {
            y[j] = x[j] + x[dof + j] * t + 0.5 * u[j] * t * t;
            y[dof + j] = x[dof + j] + u[j] * t;
        }
    });
    si->setPropagationStepSize(0.1 * (std::isfinite(ramp) ? ramp : 1.0));
    si->setMinMaxControlDuration(1, 10);
    si->setup();

    ob::ScopedState<> s0(space);
    for (unsigned j = 0; j < dof; ++j) {
        s0[j] = start[j];
        s0[dof + j] = 0.0;
    }
    auto pdef = std::make_shared<ob::ProblemDefinition>(si);
    pdef->addStartState(s0);
    auto goal = std::make_shared<Goal>(si, h);
    pdef->setGoal(goal);

    ob::PlannerPtr planner;
    if (name == "rrt") {
        planner = std::make_shared<oc::RRT>(si);
    } else if (name == "sst") {
        planner = std::make_shared<oc::SST>(si);
    } else {
        planner = std::make_shared<oc::KPIECE1>(si);
    }
    planner->setProblemDefinition(pdef);
    planner->setup();
    const auto t0 = std::chrono::steady_clock::now();
    // Until the goal is first reached (time to the first solution, as for our planner).
    planner->solve(ob::plannerOrTerminationCondition(
        ob::timedPlannerTerminationCondition(limit),
        ob::PlannerTerminationCondition([&goal] { return goal->reached(); })));
    const bool solved = goal->reached();
    const double elapsed =
        solved ? std::chrono::duration<double>(goal->at() - t0).count() : limit;
    ob::PlannerData data(si);
    planner->getPlannerData(data);
    double nearest = std::numeric_limits<double>::infinity();
    for (unsigned i = 0; i < data.numVertices(); ++i)
        nearest = std::min(nearest, pmt_goal_gap(h, values(data.getVertex(i).getState())));
    std::printf("%s,%s,%lu,%s,%.6f,%u,%llu,%g\n", argv[1], name.c_str(), seed, solved ? "true" : "false",
                std::min(elapsed, limit), data.numVertices(), pmt_checks(h), nearest);
    pmt_free(h);
    return 0;
}
