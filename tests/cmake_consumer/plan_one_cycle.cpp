// Plans one cycle of a scenario file with the hand-tuned weights, through the installed dse
// package only: `plan_one_cycle SCENARIO.json` prints the cycle's status and exits 0 when the
// planner found a valid policy.
#include <Eigen/Core>
#include <cstdio>
#include <dse/features.hpp>
#include <dse/planner.hpp>
#include <dse/scenario.hpp>
#include <exception>

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: plan_one_cycle SCENARIO.json\n");
    return 2;
  }
  try {
    const dse::Scenario scenario = dse::Scenario::load(argv[1]);
    dse::PlannerParams params;
    params.num_threads = 1;
    dse::Planner planner(scenario, params);
    const auto weights = dse::default_theta();
    const Eigen::Map<const Eigen::VectorXd> theta(weights.data(),
                                                  static_cast<Eigen::Index>(weights.size()));
    const dse::PolicySet& set = planner.plan(scenario.ego, theta, 0.0);
    std::printf("dse %s: %s, %d of %d policies valid, optimal %d\n", DSE_VERSION,
                dse::to_string(set.status), set.num_valid, planner.num_policies(),
                set.optimal_index);
    return set.status == dse::PlanStatus::kOk && set.optimal_index >= 0 ? 0 : 1;
  } catch (const std::exception& err) {
    std::fprintf(stderr, "plan_one_cycle: %s\n", err.what());
    return 1;
  }
}
