// Reference solve of a BAL file with Ceres (SPARSE_SCHUR, Levenberg-Marquardt), for the
// comparison in docs/benchmarks.md. Not part of the build; see README.md next to this file.
//
//   g++ -O2 -std=c++17 ceres_bal.cc -o ceres_bal $(pkg-config --cflags eigen3) -lceres -lglog
//   ./ceres_bal problem.txt [threads]
#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <cstdio>
#include <cstdlib>
#include <vector>

struct Reprojection {
  Reprojection(double x, double y) : x(x), y(y) {}
  template <typename T>
  bool operator()(const T* camera, const T* point, T* residual) const {
    T p[3];
    ceres::AngleAxisRotatePoint(camera, point, p);
    p[0] += camera[3];
    p[1] += camera[4];
    p[2] += camera[5];
    const T xp = -p[0] / p[2];
    const T yp = -p[1] / p[2];
    const T r2 = xp * xp + yp * yp;
    const T distortion = T(1.0) + r2 * (camera[7] + camera[8] * r2);
    residual[0] = camera[6] * distortion * xp - T(x);
    residual[1] = camera[6] * distortion * yp - T(y);
    return true;
  }
  double x, y;
};

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s problem.txt [threads]\n", argv[0]);
    return 2;
  }
  const int threads = argc > 2 ? std::atoi(argv[2]) : 1;
  FILE* f = std::fopen(argv[1], "r");
  if (!f) {
    std::perror(argv[1]);
    return 1;
  }
  int nc, np, no;
  if (std::fscanf(f, "%d %d %d", &nc, &np, &no) != 3) return 1;
  std::vector<int> cam(no), pt(no);
  std::vector<double> obs(2 * no), params(9 * nc + 3 * np);
  for (int i = 0; i < no; ++i)
    if (std::fscanf(f, "%d %d %lf %lf", &cam[i], &pt[i], &obs[2 * i], &obs[2 * i + 1]) != 4) return 1;
  for (auto& v : params)
    if (std::fscanf(f, "%lf", &v) != 1) return 1;
  std::fclose(f);
  double* cameras = params.data();
  double* points = params.data() + 9 * nc;
  ceres::Problem problem;
  for (int i = 0; i < no; ++i) {
    auto* cost = new ceres::AutoDiffCostFunction<Reprojection, 2, 9, 3>(
        new Reprojection(obs[2 * i], obs[2 * i + 1]));
    problem.AddResidualBlock(cost, nullptr, cameras + 9 * cam[i], points + 3 * pt[i]);
  }
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::SPARSE_SCHUR;
  options.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  options.max_num_iterations = 50;
  options.function_tolerance = 1e-6;
  options.num_threads = threads;
  options.minimizer_progress_to_stdout = false;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  const int iterations = summary.num_successful_steps + summary.num_unsuccessful_steps;
  std::printf("%s threads %d: initial %.6e final %.6e iterations %d (%d accepted) total %.1f ms, "
              "minimizer %.1f ms, %.2f ms/iteration, linear solver %s, %s\n",
              argv[1], threads, summary.initial_cost, summary.final_cost, iterations,
              summary.num_successful_steps, summary.total_time_in_seconds * 1e3,
              summary.minimizer_time_in_seconds * 1e3,
              summary.minimizer_time_in_seconds * 1e3 / (iterations > 0 ? iterations : 1),
              ceres::LinearSolverTypeToString(summary.linear_solver_type_used),
              summary.message.c_str());
  return 0;
}
