// The only translation unit that includes ITK (see itk_bridge.hpp).
#include "core/itk_bridge.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <mutex>

#include <itkImage.h>
#include <itkImageFileWriter.h>
#include <itkImageIOBase.h>
#include <itkImageIOFactory.h>
#include <itkMetaImageIOFactory.h>
#include <itkNiftiImageIOFactory.h>
#include <itkNrrdImageIOFactory.h>

#include "core/error.hpp"

namespace lungplan::io::bridge {

using IOComponent = itk::CommonEnums::IOComponent;

namespace {

// Registers exactly the formats lungplan reads and writes, once.
void register_factories() {
  static std::once_flag once;
  std::call_once(once, [] {
    // lungplan checks and reports what ITK would only warn of on stderr (a DICOM series' uneven
    // slices: core/dicom.cpp); its warnings would interleave with the progress lines.
    itk::Object::GlobalWarningDisplayOff();
    itk::NiftiImageIOFactory::RegisterOneFactory();
    itk::NrrdImageIOFactory::RegisterOneFactory();
    itk::MetaImageIOFactory::RegisterOneFactory();
  });
}

std::string describe_itk(const itk::ExceptionObject& e) {
  std::string msg = e.GetDescription();
  while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.pop_back();
  return msg;
}

std::string format_name(const std::string& io_name) {
  if (io_name.find("Nifti") != std::string::npos) return "NIfTI";
  if (io_name.find("Nrrd") != std::string::npos) return "NRRD";
  if (io_name.find("Meta") != std::string::npos) return "MetaImage";
  return io_name;
}

itk::ImageIOBase::Pointer open_io(const std::string& path) {
  register_factories();
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw_input("'" + path + "': no such file or folder");
  auto io = itk::ImageIOFactory::CreateImageIO(path.c_str(), itk::CommonEnums::IOFileMode::ReadMode);
  if (!io) {
    throw_input("'" + path +
                "' is not a volume ITK can read; accepted: a DICOM series folder, .nii, .nii.gz, .nrrd, .nhdr, "
                ".mha, .mhd");
  }
  io->SetFileName(path);
  try {
    io->ReadImageInformation();
  } catch (const itk::ExceptionObject& e) {
    throw_input("cannot read the header of '" + path + "': " + describe_itk(e));
  }
  return io;
}

Geometry geometry_of_io(const itk::ImageIOBase& io, const std::string& path) {
  const unsigned dims = io.GetNumberOfDimensions();
  if (dims < 2 || dims > 3)
    throw_input("'" + path + "' has " + std::to_string(dims) + " dimensions; a 3D volume is needed");
  if (io.GetNumberOfComponents() != 1)
    throw_input("'" + path + "' has " + std::to_string(io.GetNumberOfComponents()) +
                " components per voxel; a scalar volume is needed");
  Geometry g;
  for (unsigned d = 0; d < 3; ++d) {
    g.size[d] = d < dims ? std::int64_t(io.GetDimensions(d)) : 1;
    g.spacing[d] = d < dims ? io.GetSpacing(d) : 1.0;
    g.origin[d] = d < dims ? io.GetOrigin(d) : 0.0;
    for (unsigned r = 0; r < 3; ++r) g.direction[r * 3 + d] = r == d ? 1.0 : 0.0;
    if (d < dims) {
      const auto col = io.GetDirection(d);
      for (unsigned r = 0; r < 3; ++r) g.direction[r * 3 + d] = r < col.size() ? col[r] : (r == d ? 1.0 : 0.0);
    }
  }
  return g;
}

template <class Stored, class Out, class Convert>
void read_converted(itk::ImageIOBase& io, Out* out, std::size_t count, Convert convert) {
  if constexpr (std::is_same_v<Stored, Out>) {
    io.Read(out);
  } else {
    std::vector<Stored> tmp(count);
    io.Read(tmp.data());
    std::transform(tmp.begin(), tmp.end(), out, convert);
  }
}

template <class Out, class Convert>
void read_all(itk::ImageIOBase& io, Out* out, std::size_t count, const std::string& path, Convert convert) {
  io.SetUseStreamedReading(false);
  itk::ImageIORegion region(io.GetNumberOfDimensions());
  for (unsigned d = 0; d < io.GetNumberOfDimensions(); ++d) {
    region.SetIndex(d, 0);
    region.SetSize(d, io.GetDimensions(d));
  }
  io.SetIORegion(region);
  try {
    switch (io.GetComponentType()) {
      case IOComponent::UCHAR:
        read_converted<std::uint8_t>(io, out, count, convert);
        break;
      case IOComponent::CHAR:
        read_converted<std::int8_t>(io, out, count, convert);
        break;
      case IOComponent::USHORT:
        read_converted<std::uint16_t>(io, out, count, convert);
        break;
      case IOComponent::SHORT:
        read_converted<std::int16_t>(io, out, count, convert);
        break;
      case IOComponent::UINT:
        read_converted<std::uint32_t>(io, out, count, convert);
        break;
      case IOComponent::INT:
        read_converted<std::int32_t>(io, out, count, convert);
        break;
      case IOComponent::FLOAT:
        read_converted<float>(io, out, count, convert);
        break;
      case IOComponent::DOUBLE:
        read_converted<double>(io, out, count, convert);
        break;
      default:
        throw_input("'" + path + "' has an unsupported voxel type " +
                    itk::ImageIOBase::GetComponentTypeAsString(io.GetComponentType()));
    }
  } catch (const itk::ExceptionObject& e) {
    throw_input("cannot read the voxels of '" + path + "' (truncated or corrupt?): " + describe_itk(e));
  }
}

std::int16_t to_hu(double v) {
  const double r = std::round(v);
  return std::int16_t(std::clamp(r, -32768.0, 32767.0));
}

template <class T>
void write_typed(const std::string& path, const Geometry& g, const T* data) {
  using Image = itk::Image<T, 3>;
  auto img = Image::New();
  typename Image::RegionType region;
  typename Image::SpacingType spacing;
  typename Image::PointType origin;
  typename Image::DirectionType direction;
  std::size_t count = 1;
  for (unsigned d = 0; d < 3; ++d) {
    region.SetSize(d, itk::SizeValueType(g.size[d]));
    region.SetIndex(d, 0);
    spacing[d] = g.spacing[d];
    origin[d] = g.origin[d];
    for (unsigned r = 0; r < 3; ++r) direction(r, d) = g.direction[r * 3 + d];
    count *= std::size_t(g.size[d]);
  }
  img->SetRegions(region);
  img->SetSpacing(spacing);
  img->SetOrigin(origin);
  img->SetDirection(direction);
  // Borrow the buffer: ITK writes from our memory, no copy.
  img->GetPixelContainer()->SetImportPointer(const_cast<T*>(data), count, false);
  auto writer = itk::ImageFileWriter<Image>::New();
  writer->SetFileName(path);
  writer->SetInput(img);
  writer->SetUseCompression(true);
  writer->SetCompressionLevel(1);  // noisy CTs barely compress further; speed matters more
  try {
    writer->Update();
  } catch (const itk::ExceptionObject& e) {
    throw_input("cannot write '" + path + "': " + describe_itk(e));
  }
}

}  // namespace

bool can_read(const std::string& path) {
  register_factories();
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) return true;
  return static_cast<bool>(itk::ImageIOFactory::CreateImageIO(path.c_str(), itk::CommonEnums::IOFileMode::ReadMode));
}

Geometry read_header(const std::string& path, std::string* format) {
  auto io = open_io(path);
  if (format) *format = format_name(io->GetNameOfClass());
  return geometry_of_io(*io, path);
}

void read_voxels(const std::string& path, Type type, void* buffer, std::size_t count, bool* out_of_range) {
  auto io = open_io(path);
  const Geometry g = geometry_of_io(*io, path);
  if (std::size_t(g.size[0] * g.size[1] * g.size[2]) != count) throw_internal("voxel count mismatch reading " + path);
  switch (type) {
    case Type::i16:
      read_all(*io, static_cast<std::int16_t*>(buffer), count, path, [](auto v) { return to_hu(double(v)); });
      break;
    case Type::f32:
      read_all(*io, static_cast<float*>(buffer), count, path, [](auto v) { return float(v); });
      break;
    case Type::u8: {
      bool bad = false;
      read_all(*io, static_cast<std::uint8_t*>(buffer), count, path, [&](auto v) {
        const double d = double(v);
        if (d < 0 || d > 255 || d != std::floor(d)) bad = true;
        return std::uint8_t(std::clamp(d, 0.0, 255.0));
      });
      if (out_of_range) *out_of_range = bad;
      break;
    }
  }
}

void write_volume(const std::string& path, const Geometry& g, Type type, const void* data) {
  register_factories();
  switch (type) {
    case Type::u8:
      write_typed(path, g, static_cast<const std::uint8_t*>(data));
      break;
    case Type::i16:
      write_typed(path, g, static_cast<const std::int16_t*>(data));
      break;
    case Type::f32:
      write_typed(path, g, static_cast<const float*>(data));
      break;
  }
}

}  // namespace lungplan::io::bridge
