// The exact EDT against brute force and against scipy.ndimage.distance_transform_edt.
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "core/edt.hpp"
#include "core/io.hpp"
#include "core/parallel.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;

TEST(Edt, MatchesBruteForceOnAnisotropicGrids) {
  for (unsigned seed = 1; seed <= 6; ++seed) {
    Grid g;
    g.size = {std::int64_t(5 + seed * 3), std::int64_t(4 + seed * 2), std::int64_t(3 + seed)};
    g.spacing = Vec3(0.5 + 0.1 * seed, 0.7, 1.3 + 0.05 * seed);
    const Mask m = test::random_mask(g, seed % 2 ? 0.02 : 0.2, seed);
    const FloatVolume d = distance_transform(m);
    for (std::int64_t k = 0; k < g.size[2]; ++k)
      for (std::int64_t j = 0; j < g.size[1]; ++j)
        for (std::int64_t i = 0; i < g.size[0]; ++i) {
          double best = INFINITY;
          for (std::int64_t c = 0; c < g.size[2]; ++c)
            for (std::int64_t b = 0; b < g.size[1]; ++b)
              for (std::int64_t a = 0; a < g.size[0]; ++a)
                if (m(a, b, c)) {
                  const Vec3 dv((a - i) * g.spacing.x(), (b - j) * g.spacing.y(), (c - k) * g.spacing.z());
                  best = std::min(best, dv.norm());
                }
          ASSERT_NEAR(d(i, j, k), best, 1e-4) << "seed " << seed << " at " << i << "," << j << "," << k;
        }
  }
}

TEST(Edt, FeatureZeroMeasuresDepthInsideAndEmptyIsInfinite) {
  Grid g;
  g.size = {9, 9, 9};
  Mask m(g, 0);
  const FloatVolume none = distance_transform(m);
  EXPECT_TRUE(std::isinf(none(4, 4, 4)));
  for (std::int64_t k = 2; k < 7; ++k)
    for (std::int64_t j = 2; j < 7; ++j)
      for (std::int64_t i = 2; i < 7; ++i) m(i, j, k) = 1;
  const FloatVolume depth = distance_transform(m, Feature::zero);
  EXPECT_FLOAT_EQ(depth(4, 4, 4), 3.0f);
  EXPECT_FLOAT_EQ(depth(2, 4, 4), 1.0f);
  EXPECT_FLOAT_EQ(depth(0, 0, 0), 0.0f);
}

TEST(Edt, SameResultForAnyThreadCount) {
  Grid g;
  g.size = {61, 47, 33};
  g.spacing = Vec3(0.55, 0.55, 0.7);
  const Mask m = test::random_mask(g, 0.01, 9);
  const FloatVolume one = [&] {
    const ThreadLimit limit(1);
    return distance_transform(m);
  }();
  const FloatVolume two = [&] {
    const ThreadLimit limit(2);
    return distance_transform(m);
  }();
  EXPECT_EQ(one.data, two.data);
}

TEST(Edt, EqualsScipyDistanceTransformEdt) {
  test::TempDir dir("edt");
  Grid g;
  g.size = {70, 55, 40};
  g.spacing = Vec3(0.537, 0.537, 0.7);
  g.direction = Vec3(-1, -1, 1).asDiagonal();
  const Mask m = test::random_mask(g, 0.003, 11);
  io::write(dir / "mask.nii.gz", m);
  const std::string cmd = test::python() + " " + (test::source_dir() / "tests/oracles/edt.py").string() + " " +
                          (dir / "mask.nii.gz").string() + " " + (dir / "scipy.nii.gz").string();
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  const FloatVolume scipy = io::read_float(dir / "scipy.nii.gz");
  const FloatVolume ours = distance_transform(m);
  ASSERT_EQ(scipy.data.size(), ours.data.size());
  double worst = 0;
  std::size_t at = 0;
  for (std::size_t n = 0; n < ours.data.size(); ++n)
    if (const double d = std::abs(scipy.data[n] - ours.data[n]); d > worst) worst = d, at = n;
  const Index3 w = g.unlinear(at);
  EXPECT_LT(worst, 1e-4) << "at " << w[0] << "," << w[1] << "," << w[2] << ": scipy " << scipy.data[at] << ", ours "
                         << ours.data[at];
}
