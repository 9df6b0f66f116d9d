// Pinocchio's C++ API timed in a C++ loop: the three peers of the inverse-dynamics benchmark.
//
//   pinocchio_rnea          tau = rnea(q, v, a)
//   pinocchio_derivatives   tau, tau' = dtau/dq q' + dtau/dv q'' + M q'''   (computeRNEADerivatives)
//   pinocchio_second_order  tau, tau', tau'' with, for tau(q(t), q'(t), q''(t)),
//       tau'' = T_qq(q',q') + 2 T_qv(q',q'') + 2 T_qa(q',q''') + T_vv(q'',q'')
//             + T_q q'' + T_v q''' + M q''''
//     (T_va = T_aa = 0), the second derivatives from ComputeRNEASecondOrderDerivatives.
//
// Usage: pinocchio_bench URDF CALLS REPEATS [METHOD] < inputs
//   (inputs: q, dq, ddq, d3q, d4q, n each; METHOD = rnea | derivatives | second_order times only
//   that one, for instruction counting under valgrind; default all three)
// Prints one JSON object: the outputs at the given inputs (checked by the Python driver against
// the PGA result) and, per method, the ns per call of each repeat.
// Built by benchmarks/inverse_dynamics.py; see there for the compiler flags.
#include <chrono>
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include "pinocchio/algorithm/joint-configuration.hpp"
#include "pinocchio/algorithm/model.hpp"
#include "pinocchio/algorithm/rnea-derivatives.hpp"
#include "pinocchio/algorithm/rnea-second-order-derivatives.hpp"
#include "pinocchio/algorithm/rnea.hpp"
#include "pinocchio/parsers/urdf.hpp"

using namespace pinocchio;
using Vec = Eigen::VectorXd;

struct Result {
  Vec tau, dtau, ddtau;
};

// tau and tau' by the chain rule through the first-order derivatives.
static void first_order(const Model &model, Data &data, const Vec &q, const Vec *d, Result &r) {
  computeRNEADerivatives(model, data, q, d[0], d[1]);
  data.M.triangularView<Eigen::StrictlyLower>() =
      data.M.transpose().triangularView<Eigen::StrictlyLower>();
  r.tau = data.tau;
  r.dtau.noalias() = data.dtau_dq * d[0];
  r.dtau.noalias() += data.dtau_dv * d[1];
  r.dtau.noalias() += data.M * d[2];
}

// tau, tau', tau'': first-order terms as above, second-order tensors contracted.
static void second_order(const Model &model, Data &data, const Vec &q, const Vec *d, Result &r,
                         Vec &tmp) {
  first_order(model, data, q, d, r);
  ComputeRNEASecondOrderDerivatives(model, data, q, d[0], d[1]);
  const int n = model.nv;
  const double *Tqq = data.d2tau_dqdq.data(), *Tvv = data.d2tau_dvdv.data();
  const double *Tqv = data.d2tau_dqdv.data(), *Taq = data.d2tau_dadq.data();
  // column-major tensors: T(i, j, k) = T[i + n (j + n k)] = d^2 tau_i / dx_j dy_k
  r.ddtau.noalias() = data.dtau_dq * d[1];
  r.ddtau.noalias() += data.dtau_dv * d[2];
  r.ddtau.noalias() += data.M * d[3];
  for (int k = 0; k < n; ++k) {
    for (int j = 0; j < n; ++j) {
      const double cqq = d[0][j] * d[0][k], cvv = d[1][j] * d[1][k];
      const double cqv = 2 * d[0][j] * d[1][k], caq = 2 * d[2][j] * d[0][k];
      const int off = n * (j + n * k);
      for (int i = 0; i < n; ++i)
        r.ddtau[i] += cqq * Tqq[off + i] + cvv * Tvv[off + i] + cqv * Tqv[off + i] +
                      caq * Taq[off + i];
    }
  }
  (void)tmp;
}

template <class F> static std::vector<double> time_it(long calls, int repeats, F &&f) {
  std::vector<double> out;
  for (int r = 0; r < repeats; ++r) {
    auto t0 = std::chrono::steady_clock::now();
    for (long c = 0; c < calls; ++c) f(c);
    auto t1 = std::chrono::steady_clock::now();
    out.push_back(std::chrono::duration<double, std::nano>(t1 - t0).count() / calls);
  }
  return out;
}

static void print_vec(const char *name, const Vec &v) {
  std::printf("\"%s\": [", name);
  for (int i = 0; i < v.size(); ++i) std::printf("%s%.17g", i ? ", " : "", v[i]);
  std::printf("]");
}

static void print_times(const char *name, const std::vector<double> &t) {
  std::printf("\"%s\": [", name);
  for (size_t i = 0; i < t.size(); ++i) std::printf("%s%.6g", i ? ", " : "", t[i]);
  std::printf("]");
}

int main(int argc, char **argv) {
  if (argc != 4 && argc != 5) {
    std::fprintf(stderr, "usage: %s URDF CALLS REPEATS [METHOD] < inputs\n", argv[0]);
    return 2;
  }
  const std::string only = argc == 5 ? argv[4] : "";
  const long calls = std::stol(argv[2]);
  const int repeats = std::stoi(argv[3]);
  Model full;
  pinocchio::urdf::buildModel(argv[1], full);
  // The benchmark robot is the 7-joint Panda: fingers locked at their neutral position, as
  // pga_casadi.RobotModel.from_example_robot_data("panda") does.
  std::vector<JointIndex> locked;
  for (const char *name : {"panda_finger_joint1", "panda_finger_joint2"})
    if (full.existJointName(name)) locked.push_back(full.getJointId(name));
  Model model = buildReducedModel(full, locked, neutral(full));
  Data data(model);
  const int n = model.nv;
  if (model.nq != n) {
    std::fprintf(stderr, "model has nq = %d != nv = %d\n", model.nq, n);
    return 2;
  }
  Vec q(n), d[4] = {Vec(n), Vec(n), Vec(n), Vec(n)};
  for (int i = 0; i < n; ++i) std::cin >> q[i];
  for (auto &x : d)
    for (int i = 0; i < n; ++i) std::cin >> x[i];
  if (!std::cin) {
    std::fprintf(stderr, "expected 5 x %d input numbers on stdin\n", n);
    return 2;
  }

  Result r0, r1, r2;
  Vec tmp(n);
  r0.tau = rnea(model, data, q, d[0], d[1]);
  first_order(model, data, q, d, r1);
  second_order(model, data, q, d, r2, tmp);

  // Each call sees a slightly different q so nothing can be hoisted out of the loop.
  Vec qc = q;
  double sink = 0;
  auto bump = [&](long c) { qc[c % n] = q[c % n] + 1e-9 * (c & 7); };
  auto reps = [&](const char *name) { return only.empty() || only == name ? repeats : 0; };
  auto t_rnea = time_it(calls, reps("rnea"), [&](long c) {
    bump(c);
    sink += rnea(model, data, qc, d[0], d[1])[0];
  });
  Result r;
  auto t_first = time_it(calls, reps("derivatives"), [&](long c) {
    bump(c);
    first_order(model, data, qc, d, r);
    sink += r.dtau[0];
  });
  auto t_second = time_it(calls, reps("second_order"), [&](long c) {
    bump(c);
    second_order(model, data, qc, d, r, tmp);
    sink += r.ddtau[0];
  });

  std::printf("{\"n\": %d, ", n);
  print_vec("tau", r0.tau);
  std::printf(", ");
  print_vec("dtau", r1.dtau);
  std::printf(", ");
  print_vec("ddtau", r2.ddtau);
  std::printf(", \"tau_second_order\": [");
  for (int i = 0; i < n; ++i) std::printf("%s%.17g", i ? ", " : "", r2.tau[i]);
  std::printf("], \"ns_per_call\": {");
  print_times("pinocchio_rnea", t_rnea);
  std::printf(", ");
  print_times("pinocchio_derivatives", t_first);
  std::printf(", ");
  print_times("pinocchio_second_order", t_second);
  std::printf("}, \"sink\": %g}\n", sink);
  return 0;
}
