#include "qc/check/job_stage.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <sstream>

#include "core/errors.h"
#include "core/log.h"
#include "qc/check/check.h"
#include "qc/check/options.h"
#include "qc/lens/json_io.h"

namespace lensqc::qc {
namespace {

std::string UpperLabel(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return out;
}

// The record of an interpreted label (the reader refuses one given twice); null when absent.
const DcsRecord* RecordOf(const DcsJob& job, std::string_view label) {
  for (const DcsRecord& r : job.records)
    if (r.used && UpperLabel(r.label) == label) return &r;
  return nullptr;
}

// A number as the options table reads it back (shortest round trip).
std::string NumberText(double v) {
  std::ostringstream s;
  s.precision(17);
  s << v;
  return s.str();
}

// The prescription from SPH (needed), CYL, AX and ADD; a note when the job has power values but
// no sphere.
std::optional<Prescription> PrescriptionOf(const DcsJob& job, std::vector<std::string>& notes) {
  const DcsEyeValues& v = job.values;
  if (!v.sphere_dpt) {
    if (v.cylinder_dpt || v.addition_dpt)
      notes.push_back(Str(job.path, ": CYL or ADD without SPH for eye ", job.eye,
                          ": no prescription recorded"));
    return std::nullopt;
  }
  std::string text = Str(NumberText(*v.sphere_dpt), " ", NumberText(v.cylinder_dpt.value_or(0)),
                         " ", NumberText(v.axis_deg.value_or(0)));
  if (v.addition_dpt) text += " " + NumberText(*v.addition_dpt);
  try {
    return ParsePrescription(text);
  } catch (const InvalidInputError& e) {
    const DcsRecord* sph = RecordOf(job, "SPH");
    throw InvalidInputError(AtLine(job.path, sph ? sph->line : 0,
                                   Str("SPH/CYL/AX/ADD: not a prescription: ", e.what())));
  }
}

// The label's value as an option: the option (by canonical name) set from it, the label's line.
void AddValue(const DcsJob& job, std::string_view label, std::string option, std::string value,
              std::vector<JobValue>& out) {
  const DcsRecord* r = RecordOf(job, label);
  out.push_back({std::move(option), r ? r->label : std::string(label), r ? r->line : 0,
                 std::move(value), true});
}

// The fitting position: --fitting-mm when given (two numbers), else the PRP.
void ResolveFitting(const CheckOptions& o, const Vec2& prp_mm, JobResult& j) {
  if (o.fitting_mm.empty()) {
    j.fitting_mm = prp_mm;
    j.fitting_source = "the PRP";
    return;
  }
  if (o.fitting_mm.size() != 2)
    throw InvalidInputError(
        Str("--fitting-mm takes two numbers X,Y (mm, design frame), got ", o.fitting_mm.size()));
  j.fitting_mm = Vec2(o.fitting_mm[0], o.fitting_mm[1]);
  j.fitting_source = "--fitting-mm";
}

void PlaceJudgedOutline(const CheckOptions& o, const DcsJob& job, const Vec2& prp_mm,
                        JobResult& j) {
  ResolveFitting(o, prp_mm, j);
  if (!job.values.trace) {
    j.notes.push_back(Str(job.path, ": no frame trace for eye ", job.eye,
                          ": the clear aperture is judged, not the edged lens"));
    return;
  }
  j.fitting_from_box_centre_mm = FittingFromBoxCentre(job);
  if (!j.fitting_from_box_centre_mm)
    j.notes.push_back(Str(job.path, ": IPD, HBOX, DBL, SEGHT/OCHT or VBOX missing: the trace's box "
                          "centre is placed at the fitting position (", j.fitting_source, ")"));
  OutlinePlacement placement;
  placement.fitting_mm = j.fitting_mm;
  placement.fitting_from_box_centre_mm = j.fitting_from_box_centre_mm.value_or(Vec2::Zero());
  placement.edge_margin_mm = o.edge_margin_mm;
  j.outline = PlaceOutline(*job.values.trace, placement);
  j.outline_area_mm2 = j.outline->AreaMm2();
}

nlohmann::json Vec2Json(const Vec2& v) { return nlohmann::json::array({v.x(), v.y()}); }

}  // namespace

char EyeOf(const CheckOptions& options) {
  return options.eye == "R" ? 'R' : options.eye == "L" ? 'L' : 0;
}

char EyeLetter(const std::string& text, const std::string& label) {
  CheckOptions o;
  SetOptionFromText(o, *FindOption("eye"), text, label);
  return EyeOf(o);
}

std::vector<JobValue> JobValuesOf(const DcsJob& job) {
  std::vector<JobValue> out;
  if (!job.job.empty()) AddValue(job, "JOB", "job", job.job, out);
  if (job.values.index) AddValue(job, "LIND", "refractive_index", NumberText(*job.values.index), out);
  if (job.values.lens_type)
    AddValue(job, "LTYPE", "lens_type", ToString(*job.values.lens_type), out);
  return out;
}

void ApplyJobFile(const std::filesystem::path& path, char eye, CheckOptions& options,
                  bool only_defaults) {
  const DcsJob job = ReadDcsJob(path, eye);
  const CheckOptions defaults;
  for (const JobValue& v : JobValuesOf(job)) {
    const OptionSpec& spec = *FindOption(v.option);
    if (only_defaults && OptionToText(options, spec) != OptionToText(defaults, spec)) continue;
    SetOptionFromText(options, spec, v.value, AtLine(job.path, v.line, v.label));
  }
}

JobResult JobStage(const CheckOptions& options, const Vec2& prp_mm) {
  const DcsJob job = ReadDcsJob(options.job_file, EyeOf(options));
  JobResult j;
  j.path = job.path;
  j.eye = job.eye;
  j.job_id = job.job;
  j.notes = job.notes;
  j.values = JobValuesOf(job);
  for (JobValue& v : j.values) {
    const OptionSpec& spec = *FindOption(v.option);
    CheckOptions scratch = options;
    SetOptionFromText(scratch, spec, v.value, AtLine(job.path, v.line, v.label));
    v.kept = OptionToText(scratch, spec) == OptionToText(options, spec);
    LogInfo("job ", job.path, ": ", v.label, " (line ", v.line, ") -> ", v.option, " ", v.value,
            v.kept ? "" : ": overridden by a later source (--options, tolerances, command line)");
  }
  j.prescription = PrescriptionOf(job, j.notes);
  j.prism_dpt = job.values.prism_dpt;
  j.prism_base_deg = job.values.prism_base_deg;
  j.prescription_used = j.prescription && options.rx.empty() && options.rx_compensated.empty() &&
                        HasOtherSurface(options);
  if (j.prescription && !j.prescription_used)
    j.notes.push_back(
        !HasOtherSurface(options)
            ? Str("the job's prescription ", FormatPrescription(*j.prescription),
                  " is recorded; the lens's power was not judged (no other surface: "
                  "--other-design or --front-radius-mm); the verdict is not affected")
            : !options.rx_compensated.empty()
                ? Str("the job's prescription is recorded; --rx-compensated ",
                      options.rx_compensated, " is judged instead")
                : Str("the job's prescription is recorded; --rx ", options.rx, " is judged instead"));
  for (const DcsRecord& r : job.records)
    if (!r.used) j.unused.push_back(r);
  j.unused_labels = job.unused_labels;
  LogInfo("job ", job.path, ": eye ", job.eye, ", ", job.records.size(), " records, ",
          job.unused_labels, " labels not used (kept in result.json's job)");
  PlaceJudgedOutline(options, job, prp_mm, j);
  for (const std::string& note : j.notes) LogInfo("job: ", note);
  return j;
}

nlohmann::json JobJson(const JobResult& j) {
  nlohmann::json values = nlohmann::json::array();
  for (const JobValue& v : j.values)
    values.push_back({{"option", v.option}, {"label", v.label}, {"line", v.line},
                      {"value", v.value}, {"kept", v.kept}});
  nlohmann::json unused = nlohmann::json::array();
  for (const DcsRecord& r : j.unused)
    unused.push_back({{"label", r.label}, {"value", r.value}, {"line", r.line}});
  nlohmann::json out = {{"file", j.path},
                        {"eye", std::string(1, j.eye)},
                        {"job", j.job_id},
                        {"from_job", values},
                        {"prescription", j.prescription ? nlohmann::json(FormatPrescription(
                                                              *j.prescription))
                                                        : nlohmann::json()},
                        {"prescription_judged", j.prescription_used},
                        {"prism_dpt", j.prism_dpt ? Num(*j.prism_dpt) : nlohmann::json()},
                        {"prism_base_deg", j.prism_base_deg ? Num(*j.prism_base_deg) : nlohmann::json()},
                        {"unused_records", unused},
                        {"unused_labels", j.unused_labels},
                        {"notes", j.notes},
                        {"fitting_mm", Vec2Json(j.fitting_mm)},
                        {"fitting_source", j.fitting_source}};
  if (j.outline) {
    out["outline"] = {
        {"area_mm2", j.outline_area_mm2},
        {"covered_fraction", j.covered_fraction},
        {"edge_margin_mm", j.outline->edge_margin_mm},
        {"centre_mm", Vec2Json(j.outline->centre_mm)},
        {"fitting_from_box_centre_mm", j.fitting_from_box_centre_mm
                                           ? Vec2Json(*j.fitting_from_box_centre_mm)
                                           : nlohmann::json()},
        {"vertices", j.outline->vertices_mm.size()}};
  } else {
    out["outline"] = nullptr;
  }
  return out;
}

}  // namespace lensqc::qc
