// lungplan-bench: times lungplan's steps on real data and prints one JSON line per measurement.
// bench/run.py runs it beside the Python peers (scipy, scikit-image) in one run and reports ratios.
#include <unistd.h>

#include <filesystem>
#include <iomanip>
#include <iostream>
#include <map>
#include <random>
#include <sstream>

#include "core/cli.hpp"
#include "core/edt.hpp"
#include "core/fs.hpp"
#include "core/io.hpp"
#include "core/parallel.hpp"
#include "core/progress.hpp"
#include "export/surface.hpp"
#include "planner/environment.hpp"
#include "planner/targets.hpp"
#include "skeleton/reach.hpp"
#include "skeleton/thinning.hpp"
#include "skeleton/tree_builder.hpp"

using namespace lungplan;

namespace {

template <class Fn>
double best_of(int repeats, Fn fn) {
  double best = 1e30;
  for (int r = 0; r < repeats; ++r) {
    Stopwatch w;
    fn();
    best = std::min(best, w.seconds());
  }
  return best;
}

void emit(const std::string& name, const std::string& input, double seconds, const json& extra = json::object()) {
  json j{{"bench", name}, {"input", input}, {"seconds", seconds}, {"threads", threads()}};
  for (const auto& [k, v] : extra.items()) j[k] = v;
  std::cout << j.dump() << std::endl;
}

}  // namespace

// Long because it is the benchmark's command line and its list of parts, each timed in turn.
int main(int argc, char** argv) {
  return cli::run_main("lungplan-bench", [&] {
    CLI::App app{"lungplan-bench: times lungplan's steps; prints JSON lines (see bench/run.py)."};
    cli::configure_app(app);
    std::string what, input;
    int repeats = 3, n_threads = 0;
    app.add_option("what", what, "edt | thinning | skeleton | mesh | io | targets")->required();
    app.add_option("input", input, "Mask (NIfTI), or a workspace for targets")->required();
    int count = 60;
    std::int64_t seed = 1;
    double margin = 1.0;
    std::string out_csv;
    app.add_option("--count", count, "targets: how many");
    app.add_option("--seed", seed, "targets: random seed");
    app.add_option("--margin", margin, "targets: clearance beyond the collision distance (mm)");
    app.add_option("--out", out_csv, "targets: CSV to write");
    app.add_option("--repeats", repeats, "Best of this many runs");
    app.add_option("--threads", n_threads, "Threads (0 = all)");
    cli::parse(app, argc, argv);
    const ProgressScope quiet("bench", true);
    const ThreadLimit limit(n_threads);
    if (what == "targets") {
      // Random targets in the lungs, each at least `margin` beyond the collision distance from any
      // obstacle of its region, as the paper's evaluation picks them (per lobe where lobes are known).
      const auto env = planner::Environment::load(Workspace(input), RobotSettings{});
      std::mt19937_64 rng{std::uint64_t(seed)};
      const Grid& g = env.grid();
      std::vector<std::size_t> lung;
      for (std::size_t n = 0; n < env.lungs().data.size(); ++n)
        if (env.lungs().data[n]) lung.push_back(n);
      std::uniform_int_distribution<std::size_t> pick(0, lung.size() - 1);
      std::uniform_real_distribution<double> jitter(-0.5, 0.5);
      std::ostringstream csv;
      csv << "id,x,y,z,region\n" << std::setprecision(10);
      int made = 0;
      for (int tries = 0; made < count && tries < 1000000; ++tries) {
        const Index3 q = g.unlinear(lung[pick(rng)]);
        const Vec3 p =
            g.to_world(Vec3(double(q[0]) + jitter(rng), double(q[1]) + jitter(rng), double(q[2]) + jitter(rng)));
        if (!env.target_problem(p, margin).empty()) continue;
        ++made;
        csv << "t" << made << "," << p.x() << "," << p.y() << "," << p.z() << "," << env.region_name(env.region_at(p))
            << "\n";
      }
      fs::write_text_atomic(out_csv.empty() ? "targets.csv" : out_csv, csv.str());
      return 0;
    }
    if (what == "io") {
      // Reading the mask (decompression, conversion) and writing it back as .nii.gz.
      Mask mask;
      const double read = best_of(repeats, [&] { mask = io::read_mask(input); });
      const std::filesystem::path out =
          std::filesystem::temp_directory_path() / ("lungplan-bench-" + std::to_string(::getpid()) + ".nii.gz");
      const double write = best_of(repeats, [&] { io::write(out, mask); });
      const auto bytes = std::filesystem::file_size(out);
      std::filesystem::remove(out);
      emit("io_read", input, read, {{"voxels", mask.data.size()}});
      emit("io_write", input, write, {{"bytes", bytes}});
      return 0;
    }
    const Mask mask = io::read_mask(input);
    if (what == "edt") {
      // Distance to the nearest nonzero voxel, as scipy's distance_transform_edt(~mask).
      emit("edt", input, best_of(repeats, [&] { (void)distance_transform(mask); }), {{"voxels", mask.data.size()}});
    } else if (what == "thinning") {
      for (const auto& [name, mode] : std::map<std::string, skeleton::ThinningMode>{
               {"lee", skeleton::ThinningMode::lee}, {"default", skeleton::ThinningMode::preserve}})
        emit("thinning_" + name, input, best_of(repeats, [&, m = mode] { (void)skeleton::thin(mask, m); }));
    } else if (what == "skeleton") {
      // The whole skeleton and reach stages' work after reading the mask.
      const double s = best_of(repeats, [&] {
        json report;
        const Mask skel = skeleton::thin(mask, skeleton::ThinningMode::preserve);
        const Tree t = skeleton::build_tree(skel, mask, skeleton::Settings{}, report);
        (void)skeleton::compute_reach(t, mask, RobotSettings{}, skeleton::ReachSettings{});
      });
      emit("skeleton_and_reach", input, s);
    } else if (what == "mesh") {
      // Surface extraction alone (as scikit-image's marching cubes), then the export's smoothing
      // and decimation (each phase timed on its own), then the whole of it.
      exporter::Mesh extracted, smoothed, decimated;
      const double extract = best_of(repeats, [&] { extracted = exporter::extract_surface(mask); });
      const double smooth = best_of(repeats, [&] {
        smoothed = extracted;
        exporter::smooth(smoothed, exporter::SurfaceOptions{}.smoothing_iterations);
      });
      const double decimate = best_of(repeats, [&] {
        decimated = smoothed;
        exporter::decimate_fast(decimated, exporter::SurfaceOptions{}.keep_ratio);
      });
      std::size_t kept = 0;
      const double full =
          best_of(repeats, [&] { kept = exporter::surface(mask, 0, exporter::SurfaceOptions{}).size(); });
      emit("mesh_extract", input, extract, {{"triangles", extracted.size()}});
      emit("mesh_smooth", input, smooth);
      emit("mesh_decimate", input, decimate, {{"triangles", decimated.size()}});
      emit("mesh_extract_smooth_decimate", input, full, {{"triangles", kept}});
    } else {
      throw_usage("unknown benchmark '" + what + "'");
    }
    return 0;
  });
}
