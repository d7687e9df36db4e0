// Connected components against a brute-force flood fill; holes; dilation by the EDT.
#include <random>
#include <set>

#include <gtest/gtest.h>

#include "core/morphology.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;

namespace {

std::vector<std::uint64_t> brute_sizes(const Mask& m, Connectivity c) {
  std::vector<char> seen(m.data.size(), 0);
  std::vector<std::uint64_t> sizes;
  for (std::size_t n = 0; n < m.data.size(); ++n) {
    if (!m.data[n] || seen[n]) continue;
    const Mask region = flood_fill(
        m.grid, {n}, [&](std::size_t q) { return m.data[q] != 0; }, c);
    std::uint64_t s = 0;
    for (std::size_t q = 0; q < region.data.size(); ++q)
      if (region.data[q]) seen[q] = 1, ++s;
    sizes.push_back(s);
  }
  std::sort(sizes.rbegin(), sizes.rend());
  return sizes;
}

}  // namespace

TEST(Morphology, ComponentsMatchFloodFill) {
  for (unsigned seed = 1; seed <= 8; ++seed) {
    Grid g;
    g.size = {17, 13, 11};
    const Mask m = test::random_mask(g, 0.25 + 0.02 * seed, seed);
    for (auto c : {Connectivity::face6, Connectivity::full26}) {
      const Components cc = connected_components(m, c);
      EXPECT_EQ(cc.sizes, brute_sizes(m, c)) << "seed " << seed << " conn " << int(c);
    }
  }
}

TEST(Morphology, KeepLargestAndFillHoles) {
  Grid g;
  g.size = {12, 12, 12};
  Mask m(g, 0);
  for (std::int64_t k = 1; k < 8; ++k)
    for (std::int64_t j = 1; j < 8; ++j)
      for (std::int64_t i = 1; i < 8; ++i) m(i, j, k) = 1;
  m(4, 4, 4) = 0;     // a cavity
  m(10, 10, 10) = 1;  // a speck
  EXPECT_EQ(keep_largest_component(m), 7u * 7u * 7u - 1u);
  EXPECT_EQ(m(10, 10, 10), 0);
  fill_holes(m);
  EXPECT_EQ(m(4, 4, 4), 1);
  EXPECT_EQ(count_nonzero(m), 343u);
}

TEST(Morphology, DilateAndErodeByBalls) {
  Grid g;
  g.size = {21, 21, 21};
  Mask m(g, 0);
  m(10, 10, 10) = 1;
  const Mask d = dilate(m, 3.0);
  EXPECT_EQ(d(13, 10, 10), 1);
  EXPECT_EQ(d(12, 12, 10), 1);  // sqrt(8) < 3
  EXPECT_EQ(d(12, 12, 12), 0);  // sqrt(12) > 3
  const Mask e = erode(d, 1.0);
  EXPECT_EQ(e(10, 10, 10), 1);
  EXPECT_EQ(e(13, 10, 10), 0);
}

// Pockets a slice of the mask encloses are filled up to the area limit, in whichever plane
// encloses them; notches open to the outside and large enclosed regions stay.
TEST(Morphology, FillSmallHolesInAnyPlane) {
  Grid g;
  g.size = {40, 40, 40};
  g.spacing = Vec3(0.5, 0.5, 1.0);
  Mask m(g, 0);
  // A tube along x (radius 6 voxels in y and z), 30 voxels long.
  for (std::int64_t k = 0; k < 40; ++k)
    for (std::int64_t j = 0; j < 40; ++j)
      for (std::int64_t i = 5; i < 35; ++i)
        if ((j - 20) * (j - 20) + (k - 20) * (k - 20) <= 36) m(i, j, k) = 1;
  // A tunnel along the whole tube's axis: open at both ends in 3D and in the axial and coronal
  // slices, enclosed only in each sagittal (x-normal) slice, 2 x 1 voxels = 0.5 mm2.
  for (std::int64_t i = 5; i < 35; ++i) m(i, 20, 20) = m(i, 21, 20) = 0;
  // A notch from the wall inward in one slice: open to the outside.
  for (std::int64_t j = 14; j <= 18; ++j) m(10, j, 20) = 0;
  // A large pocket: 3 x 3 x 3 voxels, at least 2.25 mm2 in every plane.
  for (std::int64_t k = 16; k <= 18; ++k)
    for (std::int64_t j = 16; j <= 18; ++j)
      for (std::int64_t i = 29; i <= 31; ++i) m(i, j, k) = 0;
  Mask filled = m.clone();
  const std::uint64_t n = fill_small_holes(filled, 2.0);
  for (std::int64_t i = 5; i < 35; ++i) {
    if (i == 10) continue;
    EXPECT_EQ(filled(i, 20, 20), 1) << i;
    EXPECT_EQ(filled(i, 21, 20), 1) << i;
  }
  EXPECT_EQ(filled(10, 14, 20), 0);  // the notch
  EXPECT_EQ(filled(30, 17, 17), 0);  // the large pocket
  EXPECT_EQ(filled(4, 20, 20), 0);   // outside the tube
  EXPECT_GE(n, 2u * 28u);
  // A larger limit fills the large pocket too; 0 fills nothing.
  Mask all = m.clone();
  fill_small_holes(all, 10.0);
  EXPECT_EQ(all(30, 17, 17), 1);
  Mask none = m.clone();
  EXPECT_EQ(fill_small_holes(none, 0.0), 0u);
  EXPECT_EQ(none.data, m.data);
  // fill_holes_2d: axial (z-normal) slices only, any size. The tunnel is open in the axial slice,
  // the notch too. The large pocket is enclosed in its axial slices 17 and 18 and filled there;
  // in slice 16 its row j = 16 is the tube's edge, so it opens to the outside.
  Mask axial = m.clone();
  fill_holes_2d(axial);
  EXPECT_EQ(axial(30, 17, 17), 1);
  EXPECT_EQ(axial(30, 17, 16), 0);
  EXPECT_EQ(axial(20, 20, 20), 0);
  EXPECT_EQ(axial(10, 14, 20), 0);
  EXPECT_EQ(count_nonzero(axial), count_nonzero(m) + 18u);
}
