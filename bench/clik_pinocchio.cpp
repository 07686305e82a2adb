// The stairway CLIK of bench_ik_cpp.py in C++ over pinocchio: first order, the Jacobian
// inverse on x, y, z, phi (the rows x, y, z and the rotation about z0 of the frame
// Jacobian in the base's axes), Euler steps of dt. Reads the model (pinocchio's binary
// serialization, written from Python) and the reference rows [p, dp, phi, dphi] (binary
// doubles), runs the loop `repeats` times, prints the best time and the last q.
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/serialization.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <vector>

int main(int argc, char **argv) {
  if (argc != 7) {
    std::fprintf(stderr, "usage: %s model.bin reference.bin frame K dt repeats\n", argv[0]);
    return 2;
  }
  pinocchio::Model model;
  model.loadFromBinary(argv[1]);
  pinocchio::Data data(model);
  const auto fid = model.getFrameId(argv[3], pinocchio::BODY);
  const double K = std::atof(argv[4]), dt = std::atof(argv[5]);
  const int repeats = std::atoi(argv[6]);
  std::ifstream in(argv[2], std::ios::binary | std::ios::ate);
  const std::size_t bytes = in.tellg();
  in.seekg(0);
  std::vector<double> ref(bytes / sizeof(double));
  in.read(reinterpret_cast<char *>(ref.data()), bytes);
  const int cols = 8, N = static_cast<int>(ref.size() / cols) - 1;  // the first row is q0 (padded)
  Eigen::VectorXd q(model.nq), q0(model.nq);
  for (int i = 0; i < model.nq; ++i) q0[i] = ref[i];
  Eigen::Matrix<double, 6, Eigen::Dynamic> J(6, model.nv);
  Eigen::Matrix4d Jt;
  Eigen::Vector4d v;
  double best = 1e30;
  for (int r = 0; r < repeats; ++r) {
    q = q0;
    const auto t0 = std::chrono::steady_clock::now();
    for (int k = 0; k < N; ++k) {
      const double *row = &ref[(k + 1) * cols];
      pinocchio::framesForwardKinematics(model, data, q);
      J.setZero();
      pinocchio::computeFrameJacobian(model, data, q, fid, pinocchio::LOCAL_WORLD_ALIGNED, J);
      const auto &M = data.oMf[fid];
      const double yaw = std::atan2(M.rotation()(1, 0), M.rotation()(0, 0));
      double e_phi = row[6] - yaw;
      e_phi = std::atan2(std::sin(e_phi), std::cos(e_phi));
      for (int i = 0; i < 3; ++i) v[i] = row[3 + i] + K * (row[i] - M.translation()[i]);
      v[3] = row[7] + K * e_phi;
      Jt.topRows<3>() = J.topRows<3>();
      Jt.row(3) = J.row(5);
      q += dt * Jt.partialPivLu().solve(v);
    }
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    best = s < best ? s : best;
  }
  std::printf("%.9f", best);
  for (int i = 0; i < model.nq; ++i) std::printf(" %.17g", q[i]);
  std::printf("\n");
  return 0;
}
