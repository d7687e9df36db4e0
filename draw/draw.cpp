// The drawing kit (draw/draw.hpp).
#include "draw/draw.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include <opencv2/imgproc.hpp>
#include <png.h>
#include <zlib.h>

#include "core/error.hpp"
#include "core/fs.hpp"

namespace lungplan::draw {

WorldBox world_box(const Grid& g) {
  WorldBox b{Vec3::Constant(1e30), Vec3::Constant(-1e30)};
  for (int c = 0; c < 8; ++c) {
    const Vec3 p = g.to_world(Vec3((c & 1) ? double(g.size[0] - 1) : 0.0, (c & 2) ? double(g.size[1] - 1) : 0.0,
                                   (c & 4) ? double(g.size[2] - 1) : 0.0));
    b.lo = b.lo.cwiseMin(p);
    b.hi = b.hi.cwiseMax(p);
  }
  return b;
}

namespace {

const cv::Vec3b kLungColours[] = {{90, 200, 90},  {200, 160, 60}, {60, 140, 230},
                                  {200, 90, 200}, {90, 200, 200}, {160, 160, 255}};

void blend(cv::Vec3b& px, const cv::Vec3b& c, double a) {
  for (int ch = 0; ch < 3; ++ch) px[ch] = cv::saturate_cast<uchar>((1 - a) * px[ch] + a * c[ch]);
}

}  // namespace

SliceView render_slice(const SliceLayers& L, const Grid& g, const Vec3& centre, const Vec3& u, const Vec3& v) {
  const WorldBox box = world_box(g);
  auto extent = [&](const Vec3& axis) { return std::abs(axis.dot(box.hi - box.lo)); };
  SliceView view;
  view.u = u, view.v = v;
  view.px = std::max(g.spacing.minCoeff(), std::max(extent(u), extent(v)) / 512.0);
  const int w = std::max(1, int(extent(u) / view.px)), h = std::max(1, int(extent(v) / view.px));
  // Start at the box corner along u and v, through the centre along the normal.
  const Vec3 n = u.cross(v);
  const Vec3 mid = 0.5 * (box.lo + box.hi);
  view.origin = mid + n * n.dot(centre - mid) - u * (0.5 * w * view.px) - v * (0.5 * h * view.px);
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(0, 0, 0));
  for (int row = 0; row < h; ++row)
    for (int col = 0; col < w; ++col) {
      const Vec3 p = view.origin + u * (col * view.px) + v * (row * view.px);
      const Index3 q = g.nearest_index(p);
      if (!g.contains(q[0], q[1], q[2])) continue;
      const std::size_t idx = g.linear(q[0], q[1], q[2]);
      cv::Vec3b& out = img.at<cv::Vec3b>(row, col);
      if (L.ct) {
        const double grey = std::clamp((double(L.ct->data[idx]) + 1000.0) / 1400.0, 0.0, 1.0) * 255.0;
        out = cv::Vec3b(uchar(grey), uchar(grey), uchar(grey));
      } else {
        out = !L.lungs || !L.lungs->data[idx] ? cv::Vec3b(20, 20, 20) : cv::Vec3b(70, 70, 70);
      }
      if (L.lungs && L.lungs->data[idx]) blend(out, kLungColours[(L.lungs->data[idx] - 1) % 6], 0.25);
      if (L.risk && L.risk->data[idx] > 0.2f) blend(out, cv::Vec3b(255, 0, 255), 0.6 * double(L.risk->data[idx]));
      if (L.fissures && L.fissures->data[idx]) blend(out, cv::Vec3b(255, 255, 0), 0.7);
      if (L.vessels && L.vessels->data[idx]) blend(out, cv::Vec3b(40, 40, 255), 0.65);
      if (L.airways && L.airways->data[idx]) blend(out, cv::Vec3b(0, 230, 255), 0.65);
    }
  view.image = img;
  return view;
}

cv::Mat titled(const cv::Mat& img, const std::string& title) {
  constexpr double kScale = 0.5;
  constexpr int kBar = 24, kLine = 22;
  // Lines broken after ", " wherever the next piece would run past the image's right edge.
  std::vector<std::string> lines(1);
  for (std::size_t from = 0; from < title.size();) {
    std::size_t to = title.find(", ", from);
    to = to == std::string::npos ? title.size() : to + 2;
    const std::string piece = title.substr(from, to - from);
    int baseline = 0;
    if (!lines.back().empty() &&
        cv::getTextSize(lines.back() + piece, cv::FONT_HERSHEY_SIMPLEX, kScale, 1, &baseline).width > img.cols - 12)
      lines.emplace_back();
    lines.back() += piece;
    from = to;
  }
  const int bar = kBar + kLine * (int(lines.size()) - 1);
  cv::Mat out(img.rows + bar, img.cols, CV_8UC3, cv::Scalar(30, 30, 30));
  img.copyTo(out(cv::Rect(0, bar, img.cols, img.rows)));
  for (std::size_t i = 0; i < lines.size(); ++i)
    cv::putText(out, lines[i], {6, 17 + kLine * int(i)}, cv::FONT_HERSHEY_SIMPLEX, kScale, {255, 255, 255}, 1,
                cv::LINE_AA);
  return out;
}

cv::Mat side_by_side(const std::vector<cv::Mat>& panels) {
  int h = 0, w = 0;
  for (const auto& p : panels) h = std::max(h, p.rows), w += p.cols + 4;
  cv::Mat out(h, w, CV_8UC3, cv::Scalar(30, 30, 30));
  int x = 0;
  for (const auto& p : panels) {
    p.copyTo(out(cv::Rect(x, 0, p.cols, p.rows)));
    x += p.cols + 4;
  }
  return out;
}

namespace {

// An 8-bit grey or BGR image as PNG, by libpng with the settings OpenCV's imwrite uses by default
// (the SUB filter, zlib's fastest level, run-length strategy), so the files are the same bytes it
// wrote. Not through OpenCV's imgcodecs: that module links about 120 shared libraries (GDAL, codecs
// of video and of every image format), which cost each lungplan process 0.1 s at start-up.
bool encode_png(const std::filesystem::path& path, const cv::Mat& img) {
  if (img.depth() != CV_8U || (img.channels() != 1 && img.channels() != 3) || img.empty()) return false;
  std::FILE* file = std::fopen(path.c_str(), "wb");
  if (!file) return false;
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  std::vector<png_bytep> rows(std::size_t(img.rows));
  for (int r = 0; r < img.rows; ++r) rows[std::size_t(r)] = const_cast<png_bytep>(img.ptr<std::uint8_t>(r));
  bool ok = false;
  // libpng reports an error by longjmp to here; nothing with a destructor is made after it.
  if (png && info && setjmp(png_jmpbuf(png)) == 0) {
    png_init_io(png, file);
    png_set_filter(png, PNG_FILTER_TYPE_BASE, PNG_FILTER_SUB);
    png_set_compression_level(png, Z_BEST_SPEED);
    png_set_compression_strategy(png, Z_RLE);
    png_set_IHDR(png, info, png_uint_32(img.cols), png_uint_32(img.rows), 8,
                 img.channels() == 1 ? PNG_COLOR_TYPE_GRAY : PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
                 PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(png, info);
    if (img.channels() == 3) png_set_bgr(png);
    png_write_image(png, rows.data());
    png_write_end(png, info);
    ok = true;
  }
  png_destroy_write_struct(&png, &info);
  return std::fclose(file) == 0 && ok;
}

}  // namespace

void write_png(const std::filesystem::path& path, const cv::Mat& img) {
  fs::AtomicFile f(path);
  if (!encode_png(f.path(), img)) throw_input("cannot write '" + path.string() + "' (disk full or read-only?)");
  f.commit();
}

namespace {

struct LobeColour {
  const char* lobe;
  cv::Scalar bgr;
  const char* name;  // the colour in words, for the legend
};
const LobeColour kLobeColours[] = {{"RUL", {60, 60, 230}, "red"},
                                   {"RML", {0, 165, 255}, "orange"},
                                   {"RLL", {0, 220, 220}, "yellow"},
                                   {"LUL", {80, 200, 80}, "green"},
                                   {"LLL", {230, 140, 40}, "blue"}};

cv::Scalar lobe_colour(const std::string& lobe) {
  for (const auto& c : kLobeColours)
    if (lobe == c.lobe) return c.bgr;
  return {190, 190, 190};
}

// Writes text beside the point c, at the first of a few places around it where it overlaps no
// label already placed (lobar bronchi that start at one junction would otherwise share a place);
// a label moved away from the point gets a thin line back to it.
void place_label(cv::Mat& img, std::vector<cv::Rect>& placed, const std::string& text, cv::Point c,
                 const cv::Scalar& colour) {
  const double scale = 0.45;
  int base = 0;
  const cv::Size size = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &base);
  // The box a label written from origin p covers, with a 2-pixel margin.
  const auto box_at = [&](cv::Point p) {
    return cv::Rect(p.x - 2, p.y - size.height - 2, size.width + 4, size.height + base + 3);
  };
  const cv::Point offsets[] = {{9, -6},  {9, 14}, {-9 - size.width, -6},  {-9 - size.width, 14},
                               {9, -24}, {9, 32}, {-9 - size.width, -24}, {-9 - size.width, 32}};
  cv::Point at = c + offsets[0];
  for (const cv::Point& o : offsets) {
    const cv::Rect box = box_at(c + o);
    if (std::none_of(placed.begin(), placed.end(), [&](const cv::Rect& r) { return (r & box).area() > 0; })) {
      at = c + o;
      break;
    }
  }
  const cv::Rect box = box_at(at);
  placed.push_back(box);
  if (std::abs(at.y - c.y) > 14)
    cv::line(img, c, cv::Point(at.x + size.width / 2, at.y < c.y ? box.y + box.height : box.y), colour, 1, cv::LINE_AA);
  // On a dark box: a label over an airway of its own colour stays readable.
  cv::rectangle(img, box & cv::Rect(0, 0, img.cols, img.rows), {20, 20, 20}, cv::FILLED);
  cv::putText(img, text, at, cv::FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv::LINE_AA);
}

cv::Mat tree_view(const Tree& tree, const Grid& grid, const Vec3& u, const Vec3& v, const std::string& name) {
  const WorldBox b = world_box(grid);
  const Vec3 extent = b.hi - b.lo;
  const double wu = std::abs(extent.dot(u)), wv = std::abs(extent.dot(v));
  const double px = std::max(wu, wv) / 560.0;
  const int w = std::max(1, int(wu / px) + 1), h = std::max(1, int(wv / px) + 1);
  // The corner where both axes start (u and v are world axes or their opposites): for a
  // downward v, the top.
  Vec3 corner = b.lo;
  for (int d = 0; d < 3; ++d)
    if (u[d] < 0 || v[d] < 0) corner[d] = b.hi[d];
  const auto at = [&](const Vec3& p) {
    return cv::Point(int((p - corner).dot(u) / px), int((p - corner).dot(v) / px));
  };
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(0, 0, 0));
  for (const auto& e : tree.edges) {
    const int width = std::max(1, int(std::lround(2 * e.radius_mm / px)));
    for (std::size_t q = 1; q < e.centreline.size(); ++q)
      cv::line(img, at(e.centreline[q - 1]), at(e.centreline[q]), lobe_colour(e.lobe), width, cv::LINE_AA);
  }
  // The lobar bronchi's starts: the first edge of each lobe whose parent is not of it.
  std::vector<cv::Rect> placed;
  for (const auto& e : tree.edges) {
    if (e.lobe.empty() || e.centreline.empty()) continue;
    if (e.parent >= 0 && tree.edges[std::size_t(e.parent)].lobe == e.lobe) continue;
    const cv::Point c = at(e.centreline.front());
    cv::circle(img, c, 7, {255, 255, 255}, 1, cv::LINE_AA);
    place_label(img, placed, e.lobe, c, lobe_colour(e.lobe));
  }
  return titled(img, name);
}

}  // namespace

std::string lobe_colour_legend() {
  std::string out;
  for (const auto& c : kLobeColours) out += (out.empty() ? "" : ", ") + std::string(c.lobe) + " " + c.name;
  return out;
}

cv::Mat tree_by_lobe(const Tree& tree, const Grid& grid, const std::string& title) {
  const Vec3 x = Vec3::UnitX(), y = Vec3::UnitY(), down = -Vec3::UnitZ();
  return titled(
      side_by_side({tree_view(tree, grid, x, down, "front view"), tree_view(tree, grid, y, down, "side view")}), title);
}

}  // namespace lungplan::draw
