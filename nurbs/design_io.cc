// STEP and IGES reading and writing, through the translators' module (nurbs/exchange_module.h).
// OpenCASCADE's data-exchange layer keeps its settings in process-wide statics
// (Interface_Static), so every read and write holds one mutex.
#include <dlfcn.h>
#include <unistd.h>

#include <BRepAdaptor_Surface.hxx>
#include <BinTools.hxx>
#include <BRepBuilderAPI_MakeFace.hxx>
#include <BRepGProp.hxx>
#include <BRep_Tool.hxx>
#include <GProp_GProps.hxx>
#include <GeomConvert.hxx>
#include <Geom_BSplineSurface.hxx>
#include <Geom_RectangularTrimmedSurface.hxx>
#include <Message.hxx>
#include <Message_Messenger.hxx>
#include <Message_Printer.hxx>
#include <Message_SequenceOfPrinters.hxx>
#include <Precision.hxx>
#include <Standard_Failure.hxx>
#include <TCollection_AsciiString.hxx>
#include <TCollection_HAsciiString.hxx>
#include <TopExp.hxx>
#include <TopTools_IndexedMapOfShape.hxx>
#include <TopoDS.hxx>
#include <TopoDS_Face.hxx>
#include <TopoDS_Shape.hxx>
#include <algorithm>
#include <charconv>
#include <cstdlib>
#include <cctype>
#include <fstream>
#include <mutex>
#include <optional>
#include <sstream>
#include <system_error>

#include "core/atomic_file.h"
#include "core/cache_folder.h"
#include "core/errors.h"
#include "core/input_file.h"
#include "core/log.h"
#include "core/text.h"
#include "nurbs/design.h"
#include "nurbs/exchange_module.h"
#include "nurbs/face_surface.h"
#include "nurbs/occt_guard.h"
#include "nurbs/sag_grid_design.h"

namespace lensqc::nurbs {
namespace {

enum class Format { kStep, kIges, kSdf, kUnknown };

std::mutex& ExchangeMutex() {
  static std::mutex m;
  return m;
}

// OCCT reports through its default messenger on stdout; lensqc keeps stdout for results. The
// default printers are replaced by one that keeps the failure messages of the current read (all
// reads hold ExchangeMutex), so that they can go into the exception's text.
class FailCollector final : public Message_Printer {
 public:
  mutable std::vector<std::string> fails;  // written under ExchangeMutex only

 protected:
  void send(const TCollection_AsciiString& text, const Message_Gravity gravity) const override {
    if (gravity >= Message_Fail && fails.size() < 20) fails.emplace_back(text.ToCString());
  }
};

FailCollector& OcctFailures() {
  static Handle(FailCollector) collector = [] {
    Handle(FailCollector) c = new FailCollector;
    const Handle(Message_Messenger)& messenger = Message::DefaultMessenger();
    Message_SequenceOfPrinters printers = messenger->Printers();
    for (Message_SequenceOfPrinters::Iterator it(printers); it.More(); it.Next())
      messenger->RemovePrinter(it.Value());
    messenger->AddPrinter(c);
    return c;
  }();
  return *collector;
}

// Starts collecting OCCT's failure messages for one read or write (under ExchangeMutex).
void QuietOcctMessages() { OcctFailures().fails.clear(); }

// The first failure message OCCT reported since QuietOcctMessages, trimmed, or "".
std::string FirstOcctFailure() {
  for (std::string text : OcctFailures().fails) {
    const size_t a = text.find_first_not_of(" *\t\r\n");
    const size_t b = text.find_last_not_of(" *\t\r\n");
    if (a != std::string::npos) return text.substr(a, b - a + 1);
  }
  return "";
}

Format FormatOf(const std::filesystem::path& path) {
  const std::string ext = AsciiLower(path.extension().string());
  if (ext == ".step" || ext == ".stp") return Format::kStep;
  if (ext == ".iges" || ext == ".igs") return Format::kIges;
  if (ext == ".sdf") return Format::kSdf;  // a DCS sag grid (nurbs/sag_grid_design.h)
  return Format::kUnknown;
}

const char* SurfaceTypeName(const TopoDS_Face& face) {
  switch (BRepAdaptor_Surface(face).GetType()) {
    case GeomAbs_Plane:
      return "Plane";
    case GeomAbs_Cylinder:
      return "CylindricalSurface";
    case GeomAbs_Cone:
      return "ConicalSurface";
    case GeomAbs_Sphere:
      return "SphericalSurface";
    case GeomAbs_Torus:
      return "ToroidalSurface";
    case GeomAbs_BezierSurface:
      return "BezierSurface";
    case GeomAbs_BSplineSurface:
      return "BSplineSurface";
    case GeomAbs_SurfaceOfRevolution:
      return "SurfaceOfRevolution";
    case GeomAbs_SurfaceOfExtrusion:
      return "SurfaceOfExtrusion";
    case GeomAbs_OffsetSurface:
      return "OffsetSurface";
    default:
      return "OtherSurface";
  }
}

// Every face's FaceInfo and ExactSurface: area, centroid and the xy-projected area by quadrature
// over an untrimmed B-spline face's knot spans (NaturalSplineIntegrals), else the area and
// centroid from OCCT's GProp and the projected area sampled on the face's ExactSurface; bounds
// from the ExactSurface (built for every face; the chosen one is kept). A face that
// cannot be built has a null surface (with a warning) and a projected area of 0, so the rule never
// picks it. `known`, if it has one entry per face, is what an earlier call found for the same
// shape (the design cache keeps it): its areas, centroids, projected areas and bounds are taken
// instead of integrated and searched for again (half of a warm design read).
std::vector<FaceInfo> DescribeFaces(const std::string& where,
                                    const TopTools_IndexedMapOfShape& faces,
                                    const std::vector<FaceInfo>* known,
                                    std::vector<std::shared_ptr<const ExactSurface>>* surfaces) {
  if (known && known->size() != static_cast<size_t>(faces.Extent())) known = nullptr;
  std::vector<FaceInfo> infos;
  for (int i = 1; i <= faces.Extent(); ++i) {
    const TopoDS_Face& face = TopoDS::Face(faces(i));
    const FaceInfo* facts = known ? &(*known)[static_cast<size_t>(i - 1)] : nullptr;
    FaceInfo info;
    info.index = i - 1;
    info.surface_type = SurfaceTypeName(face);
    std::shared_ptr<const ExactSurface> surface;
    try {
      surface = internal::MakeFaceSurface(face, Str("face ", info.index, " of ", where),
                                          facts ? &facts->bounds : nullptr);
      info.bounds = surface->Bounds();
    } catch (const Error& e) {
      LogWarning(where, ": face ", info.index, " is skipped: ", e.what());
    }
    // The figures: from the design cache, by quadrature over an untrimmed B-spline's knot spans,
    // or by OCCT's GProp and the sampled projected area.
    const std::optional<internal::FaceIntegrals> integrals =
        facts || !surface ? std::nullopt : internal::NaturalSplineIntegrals(*surface);
    if (facts) {
      info.area_mm2 = facts->area_mm2;
      info.centroid = facts->centroid;
      info.projected_area_xy_mm2 = surface ? facts->projected_area_xy_mm2 : 0.0;
    } else if (integrals) {
      info.area_mm2 = integrals->area_mm2;
      info.centroid = integrals->centroid;
      info.projected_area_xy_mm2 = integrals->projected_area_xy_mm2;
    } else {
      GProp_GProps props;
      BRepGProp::SurfaceProperties(face, props);
      info.area_mm2 = props.Mass();
      const gp_Pnt c = props.CentreOfMass();
      info.centroid = Vec3(c.X(), c.Y(), c.Z());
      if (surface) info.projected_area_xy_mm2 = internal::ProjectedAreaXy(*surface);
    }
    surfaces->push_back(surface);
    infos.push_back(info);
  }
  return infos;
}

int ChooseFace(const std::vector<FaceInfo>& faces) {
  double best_projected = 0;
  for (const FaceInfo& f : faces)
    best_projected = std::max(best_projected, f.projected_area_xy_mm2);
  int chosen = -1;
  for (const FaceInfo& f : faces) {
    if (f.projected_area_xy_mm2 < 0.99 * best_projected) continue;
    if (chosen < 0 || f.centroid.z() > faces[chosen].centroid.z()) chosen = f.index;
  }
  return std::max(chosen, 0);
}

// IGES readers accept a file cut short and transfer what they parsed; a complete IGES file ends
// with its Terminate section, one line with 'T' in column 73.
void CheckIgesComplete(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::string line, last;
  long number = 0, last_number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.find_first_not_of(" \t") == std::string::npos) continue;
    last = line;
    last_number = number;
  }
  if (last.size() < 73 || last[72] != 'T')
    throw InvalidInputError(AtLine(path.string(), last_number,
                                   "not a complete IGES file (no Terminate section at the end)"));
}

// STEP nests parameter lists in parentheses, a handful of levels in any real file; OCCT's parser
// recurses once per level. Deeper than kMaxStepNesting is refused before OCCT sees the file.
// Strings ('...', '' inside is a quote) and comments (/* ... */) are skipped.
constexpr int kMaxStepNesting = 1000;

void CheckStepNesting(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::vector<char> buffer(1 << 16);
  enum class State { kCode, kString, kComment } state = State::kCode;
  int depth = 0;
  long line = 1;
  char previous = 0;
  while (in) {
    in.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
    const std::streamsize got = in.gcount();
    for (std::streamsize i = 0; i < got; ++i) {
      const char c = buffer[static_cast<size_t>(i)];
      if (c == '\n') ++line;
      switch (state) {
        case State::kCode:
          if (c == '\'') state = State::kString;
          else if (c == '*' && previous == '/') state = State::kComment;
          else if (c == '(' && ++depth > kMaxStepNesting)
            throw InvalidInputError(AtLine(path.string(), line,
                                           Str("parentheses nested deeper than ", kMaxStepNesting,
                                               " levels: not a usable STEP file")));
          else if (c == ')' && depth > 0) --depth;
          break;
        case State::kString:  // '' inside a string reads as leaving and re-entering it
          if (c == '\'') state = State::kCode;
          break;
        case State::kComment:
          if (c == '/' && previous == '*') state = State::kCode;
          break;
      }
      previous = state == State::kComment && c == '*' && previous == '/' ? 0 : c;
    }
  }
}

struct Loaded {
  TopoDS_Shape shape;
  std::string declared_unit;
  std::string failures;  // entities OCCT failed to load or transfer, "" if none
  std::optional<std::vector<FaceInfo>> faces;  // from the design cache, if read from it
  std::filesystem::path cache_to_write;        // where the design cache is missing, if anywhere
};

// The translator module of a format (nurbs/exchange_module.h), loaded on its first use, found
// from where the running program is (never from a path fixed at build time: a moved or copied
// build tree uses its own modules, and no other folder is trusted): beside the executable, in
// ../lib/lensqc of it (an installed tree), or in the build tree the executable lies in (the
// nearest folder above it with a CMakeCache.txt, then nurbs/); LENSQC_EXCHANGE_DIR names the
// folder explicitly. The module must be this build's (the same layout, lensqc version and
// format). Throws IoError naming every place tried. Called under ExchangeMutex.
const internal::ExchangeApi& Exchange(const std::string& where, Format format) {
  const bool step = format == Format::kStep;
  static const internal::ExchangeApi* apis[2] = {nullptr, nullptr};
  const internal::ExchangeApi*& api = apis[step ? 0 : 1];
  if (api) return *api;
  namespace fs = std::filesystem;
  const char* format_name = step ? "STEP" : "IGES";
  const std::string module = step ? "liblensqc_exchange_step.so" : "liblensqc_exchange_iges.so";
  std::vector<fs::path> candidates;
  if (const char* env = std::getenv("LENSQC_EXCHANGE_DIR"); env && *env) {
    candidates.push_back(fs::path(env) / module);
  } else {
    std::error_code ec;
    const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
    if (!ec) {
      const fs::path dir = exe.parent_path();
      candidates.push_back(dir / module);
      candidates.push_back((dir / ".." / "lib" / "lensqc" / module).lexically_normal());
      for (fs::path up = dir; !up.empty(); up = up.parent_path()) {
        if (fs::exists(up / "CMakeCache.txt", ec)) {
          candidates.push_back(up / "nurbs" / module);
          break;
        }
        if (up == up.root_path()) break;
      }
    }
  }
  std::string tried;
  for (const fs::path& file : candidates) {
    std::error_code ec;
    if (!fs::exists(file, ec)) {
      tried += Str(tried.empty() ? "" : "; ", file.string(), ": no such file");
      continue;
    }
    void* lib = ::dlopen(file.c_str(), RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
      const char* why = ::dlerror();
      tried += Str(tried.empty() ? "" : "; ", why ? why : file.c_str());
      continue;
    }
    using Entry = const internal::ExchangeApi* (*)();
    const auto entry = reinterpret_cast<Entry>(::dlsym(lib, "lensqc_exchange_api"));
    const internal::ExchangeApi* found = entry ? entry() : nullptr;
    if (!found || found->abi != internal::kExchangeAbi ||
        found->api_size != sizeof(internal::ExchangeApi) ||
        found->read_size != sizeof(internal::ExchangeRead) || !found->version ||
        std::string(found->version) != LENSQC_VERSION || !found->format ||
        std::string(found->format) != format_name || !found->read || !found->write) {
      tried += Str(tried.empty() ? "" : "; ", file.string(),
                   ": not this build's ", format_name, " translator module");
      ::dlclose(lib);
      continue;
    }
    api = found;  // kept loaded for the process's life
    return *api;
  }
  const char* old_variable = std::getenv("LENSQC_EXCHANGE_MODULE");
  throw IoError(Str(where, ": cannot load lensqc's ", format_name, " translator module (", tried,
                    "); set LENSQC_EXCHANGE_DIR to the folder that holds it",
                    old_variable && *old_variable
                        ? " (LENSQC_EXCHANGE_MODULE, which named one module file, is no longer read)"
                        : ""));
}

Loaded LoadShape(const std::string& where, Format format) {
  const bool step = format == Format::kStep;
  internal::ExchangeRead read;
  Exchange(where, format).read(where.c_str(), &read);
  if (!read.refused_setting.empty())
    throw SolverError("OpenCASCADE refused " + read.refused_setting);
  if (!read.readable) {
    std::string failed = read.read_failures;
    if (failed.empty()) failed = FirstOcctFailure();
    throw InvalidInputError(Str(where, ": not a readable ", step ? "STEP" : "IGES", " file",
                                failed.empty() ? "" : " (" + failed + ")"));
  }
  Loaded out;
  out.declared_unit = read.declared_unit;
  out.shape = read.shape;
  if (out.shape.IsNull()) {
    const std::string why =
        !read.transfer_failures.empty() ? read.transfer_failures : read.load_failures;
    throw InvalidInputError(Str(where, ": no shape could be transferred from ", read.entities,
                                " entities", why.empty() ? "" : " (" + why + ")"));
  }
  out.failures = !read.transfer_failures.empty() ? read.transfer_failures : read.load_failures;
  if (!out.failures.empty()) LogWarning(where, ": ", out.failures);
  return out;
}

// The design cache: "LENSQC-DESIGN 3", the declared unit and the load failures on a line each,
// "faces N" and one line per face (its FaceInfo's numbers as exact hexadecimal floats), then the
// shape as BinTools writes it (exact doubles: the same faces, the same surfaces, the same facts).
// The number is the format's and the facts' version: it changes with the way they are computed
// (NaturalSplineIntegrals, GProp's area and centroid, ProjectedAreaXy, FaceSurface's bounds), so
// that a later build never takes an earlier one's figures for its own (3: the quadrature).
constexpr char kDesignCacheMagic[] = "LENSQC-DESIGN 3";

std::filesystem::path DesignCacheFile(const DesignReadOptions& o, Format format) {
  return o.cache_dir / Str("design-", o.sha256, format == Format::kStep ? ".step" : ".iges", ".brep");
}

// A face's cached numbers: area, projected area, centroid, bounds (min, max).
std::string FaceFactsLine(const FaceInfo& f) {
  std::string out;
  for (double v : {f.area_mm2, f.projected_area_xy_mm2, f.centroid.x(), f.centroid.y(),
                   f.centroid.z(), f.bounds.min.x(), f.bounds.min.y(), f.bounds.min.z(),
                   f.bounds.max.x(), f.bounds.max.y(), f.bounds.max.z()}) {
    char buf[40];
    out.append(buf, std::to_chars(buf, buf + sizeof buf, v, std::chars_format::hex).ptr);
    out += ' ';
  }
  out.back() = '\n';
  return out;
}

std::optional<FaceInfo> ParseFaceFacts(const std::string& line) {
  double v[11];
  const char* at = line.data();
  const char* const end = line.data() + line.size();
  for (double& x : v) {
    while (at < end && *at == ' ') ++at;
    const auto [next, ec] = std::from_chars(at, end, x, std::chars_format::hex);
    if (ec != std::errc()) return std::nullopt;
    at = next;
  }
  if (at != end) return std::nullopt;
  FaceInfo f;
  f.area_mm2 = v[0];
  f.projected_area_xy_mm2 = v[1];
  f.centroid = Vec3(v[2], v[3], v[4]);
  f.bounds.min = Vec3(v[5], v[6], v[7]);
  f.bounds.max = Vec3(v[8], v[9], v[10]);
  return f;
}

std::optional<Loaded> ReadCachedShape(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) return std::nullopt;
  Loaded out;
  std::string magic, count;
  if (!std::getline(in, magic) || magic != kDesignCacheMagic ||
      !std::getline(in, out.declared_unit) || !std::getline(in, out.failures) ||
      !std::getline(in, count) || count.rfind("faces ", 0) != 0)
    return std::nullopt;
  const long n = std::strtol(count.c_str() + 6, nullptr, 10);
  if (n < 0 || n > 1'000'000) return std::nullopt;
  out.faces.emplace();
  for (long i = 0; i < n; ++i) {
    std::string line;
    std::optional<FaceInfo> f;
    if (!std::getline(in, line) || !(f = ParseFaceFacts(line))) return std::nullopt;
    out.faces->push_back(*f);
  }
  try {
    BinTools::Read(out.shape, in);
  } catch (const Standard_Failure&) {
    return std::nullopt;
  }
  if (out.shape.IsNull() || in.bad()) return std::nullopt;
  return out;
}

void WriteCachedShape(const std::filesystem::path& file, const Loaded& loaded,
                      const std::vector<FaceInfo>& faces) {
  std::ostringstream bytes(std::ios::binary);
  auto one_line = [](std::string text) {
    std::replace(text.begin(), text.end(), '\n', ' ');
    return text;
  };
  bytes << kDesignCacheMagic << "\n" << one_line(loaded.declared_unit) << "\n"
        << one_line(loaded.failures) << "\nfaces " << faces.size() << "\n";
  for (const FaceInfo& f : faces) bytes << FaceFactsLine(f);
  try {
    BinTools::Write(loaded.shape, bytes);
    std::error_code ec;
    std::filesystem::create_directories(file.parent_path(), ec);
    WriteFileAtomically(file, bytes.str());
    TrimCacheFolderNowAndThen(file.parent_path());
  } catch (const std::exception& e) {
    LogDebug(file.string(), ": design cache not written: ", e.what());
  } catch (const Standard_Failure& e) {
    LogDebug(file.string(), ": design cache not written: ", e.GetMessageString());
  }
}

// The shape from the design cache, or translated (then Loaded::cache_to_write says where the
// cache is to be written, once its faces are described).
Loaded LoadShapeCached(const std::string& where, Format format, const DesignReadOptions& o) {
  if (o.cache_dir.empty() || o.sha256.empty()) return LoadShape(where, format);
  const std::filesystem::path file = DesignCacheFile(o, format);
  if (std::optional<Loaded> cached = ReadCachedShape(file)) {
    MarkCacheFileUsed(file);
    LogDebug(where, ": shape read from the design cache ", file.string());
    if (!cached->failures.empty()) LogWarning(where, ": ", cached->failures);
    return std::move(*cached);
  }
  Loaded loaded = LoadShape(where, format);
  loaded.cache_to_write = file;
  return loaded;
}

}  // namespace

void DesignReadOptions::Validate() const {
  if (face && *face < 0)
    throw InvalidInputError(Str("DesignReadOptions: face must be 0 or more, got ", *face));
  if (!sha256.empty() && (sha256.size() != 64 ||
                          sha256.find_first_not_of("0123456789abcdef") != std::string::npos))
    throw InvalidInputError("DesignReadOptions: sha256 must be 64 lower-case hex digits");
}

Design ReadDesign(const std::filesystem::path& path, const DesignReadOptions& options) {
  options.Validate();
  const std::string where = path.string();
  OpenForReading(path);  // missing, a folder or unreadable: said before anything else
  const Format format = FormatOf(path);
  if (format == Format::kSdf) {
    if (options.face && *options.face != 0)
      throw InvalidInputError(Str(where, ": face ", *options.face,
                                  " requested but a sag grid has 1 face (index 0)"));
    return ReadSagGridDesign(path);
  }
  if (format == Format::kUnknown)
    throw InvalidInputError(where + ": unknown extension '" + path.extension().string() +
                            "' (expected .step, .stp, .iges, .igs or .sdf)");
  if (format == Format::kIges) CheckIgesComplete(path);
  if (format == Format::kStep) CheckStepNesting(path);
  Design design;
  design.path = path;
  design.format = format == Format::kStep ? "STEP" : "IGES";
  std::vector<std::shared_ptr<const ExactSurface>> surfaces;
  {
    std::lock_guard<std::mutex> lock(ExchangeMutex());
    internal::RunContainingCrashes(where, [&] {
      QuietOcctMessages();
      Loaded loaded = LoadShapeCached(where, format, options);
      design.declared_unit = loaded.declared_unit;
      TopTools_IndexedMapOfShape faces;
      TopExp::MapShapes(loaded.shape, TopAbs_FACE, faces);
      if (faces.IsEmpty())
        throw InvalidInputError(where + ": the file holds no face" +
                                (loaded.failures.empty() ? "" : " (" + loaded.failures + ")"));
      design.faces =
          DescribeFaces(where, faces, loaded.faces ? &*loaded.faces : nullptr, &surfaces);
      if (!loaded.cache_to_write.empty())
        WriteCachedShape(loaded.cache_to_write, loaded, design.faces);
    });
  }
  const int n = static_cast<int>(design.faces.size());
  if (options.face) {
    if (*options.face >= n)
      throw InvalidInputError(Str(where, ": face ", *options.face, " requested but the file has ",
                                  n,
                                  n == 1 ? " face (index 0)" : " faces (0 to " + Str(n - 1) + ")"));
    design.face_index = *options.face;
    design.selection_rule = Str("face ", design.face_index, " of ", n, ": chosen by the caller");
  } else {
    design.face_index = ChooseFace(design.faces);
    const FaceInfo& f = design.faces[design.face_index];
    design.selection_rule =
        Str("face ", f.index, " of ", n, ": ", kSelectionRule, " (projected ",
            f.projected_area_xy_mm2, " mm2, centroid z ", f.centroid.z(), " mm)");
  }
  design.surface = surfaces[design.face_index];
  if (!design.surface)
    throw InvalidInputError(Str(where, ": face ", design.face_index, " (",
                                design.faces[design.face_index].surface_type,
                                ") has no usable surface"));
  LogInfo("read ", where, " (", design.format, ", unit ", design.declared_unit,
          "): ", design.selection_rule);
  return design;
}

void ForgetCachedDesign(const DesignReadOptions& options) {
  if (options.cache_dir.empty() || options.sha256.empty()) return;
  for (Format format : {Format::kStep, Format::kIges}) {
    std::error_code ec;
    std::filesystem::remove(DesignCacheFile(options, format), ec);
  }
}

void WriteDesign(const ExactSurface& surface, const std::filesystem::path& path) {
  const std::string where = path.string();
  const TopoDS_Face* face = internal::FaceOf(surface);
  if (!face)
    throw InvalidInputError(where + ": WriteDesign needs a surface made by lensqc::nurbs (" +
                            surface.Describe() + ")");
  const Format format = FormatOf(path);
  if (format == Format::kUnknown || format == Format::kSdf)
    throw InvalidInputError(where + ": unknown extension '" + path.extension().string() +
                            "' (expected .step, .stp, .iges or .igs)");
  std::error_code ec;
  const std::filesystem::path folder = path.has_parent_path() ? path.parent_path() : ".";
  if (!std::filesystem::is_directory(folder, ec)) throw IoError(where + ": folder does not exist");
  const std::filesystem::path tmp = folder / Str(".", path.filename().string(), ".", ::getpid(),
                                                 ".tmp", path.extension().string());
  try {
    std::lock_guard<std::mutex> lock(ExchangeMutex());
    QuietOcctMessages();
    TopoDS_Face out = *face;
    if (internal::HasNaturalBoundary(surface)) {
      // A bare B-spline face over the parameter box.
      Handle(Geom_Surface) s = BRep_Tool::Surface(*face);
      Handle(Geom_BSplineSurface) bs = Handle(Geom_BSplineSurface)::DownCast(s);
      UvBox box = surface.Domain();
      if (bs.IsNull()) {  // the box's patch, converted: same geometry, new parametrisation
        bs = GeomConvert::SurfaceToBSplineSurface(new Geom_RectangularTrimmedSurface(
            s, box.min.x(), box.max.x(), box.min.y(), box.max.y()));
        bs->Bounds(box.min.x(), box.max.x(), box.min.y(), box.max.y());
      }
      BRepBuilderAPI_MakeFace make(bs, box.min.x(), box.max.x(), box.min.y(), box.max.y(),
                                   Precision::Confusion());
      if (!make.IsDone()) throw InvalidInputError(where + ": could not make a face to write");
      out = make.Face();
    }
    const bool ok = Exchange(where, format).write(out, tmp.string().c_str());
    if (!ok) {
      std::filesystem::remove(tmp, ec);
      throw IoError(where + ": OpenCASCADE could not write the file");
    }
  } catch (const Standard_Failure& e) {
    std::filesystem::remove(tmp, ec);
    throw IoError(Str(where, ": OpenCASCADE failed writing it: ", e.GetMessageString()));
  }
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    const std::string why = ec.message();
    std::filesystem::remove(tmp, ec);
    throw IoError(where + ": cannot rename the temporary file into place: " + why);
  }
}

}  // namespace lensqc::nurbs
