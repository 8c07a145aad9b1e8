// lensqc info and lensqc tessellate: what a design file holds, and meshes of it at chord
// tolerances (the levels of detail the registration uses), each with its measured chord error.
#include <cstdio>
#include <iomanip>
#include <iostream>

#include "cli/commands.h"
#include "cli/common.h"
#include "core/atomic_file.h"
#include "core/log.h"
#include "metrology/mesh_io.h"
#include "nurbs/design.h"

namespace lensqc::cli {

nurbs::DesignReadOptions DesignOptionsFrom(const Args& args) {
  nurbs::DesignReadOptions o;
  if (args.Has("face")) o.face = args.GetInt("face");
  o.Validate();
  return o;
}

int RunInfo(const std::vector<std::string>& argv) {
  Args args("info",
            "Lists the faces of a STEP or IGES design (or the interpolated surface of a DCS sag "
            "grid) and the one lensqc checks.");
  args.Positional("DESIGN", "STEP (.step, .stp), IGES (.iges, .igs) or DCS sag grid (.sdf) file")
      .Option("face", "K", "force face K (0-based) instead of the selection rule");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  const nurbs::Design d = nurbs::ReadDesign(args.Get("DESIGN"), DesignOptionsFrom(args));
  std::cout << d.path.string() << ": " << d.format << ", declared unit " << d.declared_unit
            << ", " << d.faces.size() << " face(s)\n";
  std::cout << std::fixed << std::setprecision(3);
  for (const auto& f : d.faces) {
    std::cout << (f.index == d.face_index ? " * " : "   ") << "face " << f.index << ": "
              << f.surface_type << ", area " << f.area_mm2 << " mm2, projected on xy "
              << f.projected_area_xy_mm2 << " mm2, centroid (" << f.centroid.x() << ", "
              << f.centroid.y() << ", " << f.centroid.z() << ") mm\n";
  }
  std::cout << "chosen: face " << d.face_index << " (" << d.selection_rule << ")\n"
            << "surface: " << d.surface->Describe() << "\n";
  return kExitOk;
}

int RunTessellate(const std::vector<std::string>& argv) {
  Args args("tessellate",
            "Tessellates the design's optical surface at each chord tolerance and writes one mesh\n"
            "per level (lod_<chord>mm.<format>), with the achieved chord error measured.");
  args.Option("design", "FILE", "STEP or IGES design")
      .Option("face", "K", "force face K (0-based) instead of the selection rule")
      .Option("chord-mm", "C1,C2,...", "chord tolerances", "0.1,0.01,0.001")
      .Option("format", "EXT", "ply, obj, stl or off", "ply")
      .Option("out", "DIR", "output folder (created)");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  if (!args.Has("design") || !args.Has("out"))
    throw UsageError("tessellate needs --design FILE and --out DIR");
  const std::vector<double> chords = ParseNumberList("chord-mm", args.Get("chord-mm"));
  for (double c : chords)
    if (!(c > 0)) throw UsageError("option --chord-mm: tolerances must be positive");
  const std::string format = args.Get("format");
  if (format != "ply" && format != "obj" && format != "stl" && format != "off")
    throw UsageError("option --format: expected ply, obj, stl or off");
  const nurbs::Design d = nurbs::ReadDesign(args.Get("design"), DesignOptionsFrom(args));
  const std::filesystem::path out = args.Get("out");
  EnsureDirectory(out);
  std::cout << "chord_requested_mm  chord_achieved_mm  triangles  seconds  file\n";
  for (const Tessellation& t : TessellatePyramid(*d.surface, chords)) {
    char name[64];
    std::snprintf(name, sizeof name, "lod_%gmm.%s", t.requested_chord_mm, format.c_str());
    metrology::WriteMesh(t.mesh, out / name);
    std::cout << std::setw(18) << t.requested_chord_mm << std::setw(19) << std::scientific
              << std::setprecision(3) << t.achieved_chord_mm << std::defaultfloat << std::setw(11)
              << t.mesh.NumTriangles() << std::setw(9) << std::setprecision(3) << t.seconds << "  "
              << (out / name).string() << "\n";
  }
  return kExitOk;
}

}  // namespace lensqc::cli
