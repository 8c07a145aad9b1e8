// liblensqc_exchange_step.so and liblensqc_exchange_iges.so: OpenCASCADE's STEP or IGES
// translator behind nurbs/exchange_module.h, one module a format (LENSQC_EXCHANGE_STEP says which
// this build is). Called by nurbs/design_io.cc under its exchange mutex (the translators keep their
// settings in process-wide statics). Uses nothing of lensqc's libraries.
#include "nurbs/exchange_module.h"

#include <IFSelect_ReturnStatus.hxx>
#include <Interface_Check.hxx>
#include <Interface_CheckIterator.hxx>
#include <Interface_InterfaceModel.hxx>
#include <Interface_Static.hxx>
#if LENSQC_EXCHANGE_STEP
#include <STEPControl_Reader.hxx>
#include <STEPControl_Writer.hxx>
#include <TColStd_SequenceOfAsciiString.hxx>
#else
#include <IGESControl_Controller.hxx>
#include <IGESControl_Reader.hxx>
#include <IGESControl_Writer.hxx>
#include <IGESData_GlobalSection.hxx>
#include <IGESData_IGESModel.hxx>
#endif
#include <TCollection_HAsciiString.hxx>
#include <XSControl_TransferReader.hxx>
#include <XSControl_WorkSession.hxx>

#include <memory>
#include <sstream>
#include <vector>

namespace lensqc::nurbs::internal {
namespace {

// "entities #12, #40 failed: <first message>" from a check list, or "" when nothing failed.
std::string FailedEntities(const Interface_CheckIterator& checks,
                           const Handle(Interface_InterfaceModel) & model) {
  std::vector<std::string> labels;
  std::string first;
  for (Interface_CheckIterator it = checks; it.More(); it.Next()) {
    const Handle(Interface_Check)& check = it.Value();
    if (check.IsNull() || !check->HasFailed()) continue;
    std::string label = std::to_string(it.Number());
    if (!model.IsNull() && !check->Entity().IsNull()) {
      Handle(TCollection_HAsciiString) s = model->StringLabel(check->Entity());
      if (!s.IsNull()) label = s->ToCString();
    }
    labels.push_back(label);
    if (first.empty() && check->NbFails() > 0) {
      first = check->CFail(1);
      const size_t a = first.find_first_not_of(" \t");
      first = a == std::string::npos ? "" : first.substr(a);
    }
  }
  if (labels.empty()) return "";
  std::ostringstream out;
  out << (labels.size() == 1 ? "entity " : "entities ");
  for (size_t i = 0; i < labels.size() && i < 10; ++i) out << (i ? ", " : "") << labels[i];
  if (labels.size() > 10) out << " and " << labels.size() - 10 << " more";
  out << " failed";
  if (!first.empty()) out << ": " << first;
  return out.str();
}

#if LENSQC_EXCHANGE_STEP
using Reader = STEPControl_Reader;
constexpr const char* kFormat = "STEP";
#else
using Reader = IGESControl_Reader;
constexpr const char* kFormat = "IGES";
#endif

// The file's declared length unit, "unknown" if it declares none.
std::string DeclaredUnit(Reader& reader) {
#if LENSQC_EXCHANGE_STEP
  TColStd_SequenceOfAsciiString lengths, angles, solid_angles;
  reader.FileUnits(lengths, angles, solid_angles);
  return lengths.IsEmpty() ? "unknown" : lengths.First().ToCString();
#else
  Handle(IGESData_IGESModel) iges = Handle(IGESData_IGESModel)::DownCast(reader.Model());
  const Handle(TCollection_HAsciiString) name =
      iges.IsNull() ? nullptr : iges->GlobalSection().UnitName();
  return name.IsNull() ? "unknown" : name->ToCString();
#endif
}

void Read(const char* path, ExchangeRead* out) {
  Reader reader;
  if (!Interface_Static::SetCVal("xstep.cascade.unit", "MM")) {
    out->refused_setting = "xstep.cascade.unit = MM";
    return;
  }
  const IFSelect_ReturnStatus status = reader.ReadFile(path);
  Handle(Interface_InterfaceModel) model = reader.Model();
  out->entities = model.IsNull() ? 0 : model->NbEntities();
  if (status != IFSelect_RetDone || model.IsNull() || model->NbEntities() == 0) {
    out->read_failures =
        model.IsNull() ? "" : FailedEntities(reader.WS()->ModelCheckList(), model);
    return;
  }
  out->readable = true;
  out->declared_unit = DeclaredUnit(reader);
  out->load_failures = FailedEntities(reader.WS()->ModelCheckList(), model);
  const int roots = reader.TransferRoots();
  out->transfer_failures = FailedEntities(reader.WS()->TransferReader()->LastCheckList(), model);
  out->shape = roots > 0 ? reader.OneShape() : TopoDS_Shape();
}

bool Write(const TopoDS_Shape& face, const char* path) {
#if LENSQC_EXCHANGE_STEP
  STEPControl_Writer writer;
  Interface_Static::SetCVal("write.step.unit", "MM");
  return writer.Transfer(face, STEPControl_AsIs) == IFSelect_RetDone &&
         writer.Write(path) == IFSelect_RetDone;
#else
  IGESControl_Controller::Init();
  IGESControl_Writer writer("MM", 0);
  if (!writer.AddShape(face)) return false;
  writer.ComputeModel();
  return writer.Write(path);
#endif
}

}  // namespace
}  // namespace lensqc::nurbs::internal

extern "C" __attribute__((visibility("default"))) const lensqc::nurbs::internal::ExchangeApi*
lensqc_exchange_api() {
  static const lensqc::nurbs::internal::ExchangeApi api = [] {
    lensqc::nurbs::internal::ExchangeApi a;
    a.version = LENSQC_VERSION;
    a.format = lensqc::nurbs::internal::kFormat;
    a.read = &lensqc::nurbs::internal::Read;
    a.write = &lensqc::nurbs::internal::Write;
    return a;
  }();
  return &api;
}
