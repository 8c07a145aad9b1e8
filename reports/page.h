// One-page PNG reports built from panels: colour-coded maps of a per-vertex field over a mesh
// (seen from +z, x to the right, y up), histograms and text tables, under a header band.
// The page is rendered with OpenCV and written atomically; OpenCV stays out of this header.
#pragma once

#include <cstdint>
#include <filesystem>
#include <limits>
#include <optional>
#include <string>
#include <utility>
#include <variant>
#include <vector>

#include "core/mesh.h"
#include "reports/colormap.h"
#include "reports/placement_panel.h"
#include "reports/png.h"
#include "reports/reference_panel.h"
#include "reports/zernike_chart.h"

namespace lensqc::reports {

// What a colour scale leaves out: the finite values beyond each end of `range`, and the true
// extremes, which a map or histogram names under its drawing.
struct RangeClipping {
  int finite = 0;                                             // finite values (the rest are holes)
  int below = 0;                                              // finite values under range.min
  int above = 0;                                              // finite values over range.max
  double lowest = std::numeric_limits<double>::quiet_NaN();   // least finite value (NaN: none)
  double highest = std::numeric_limits<double>::quiet_NaN();  // greatest finite value
};

// A scalar field over a mesh, drawn as a filled colour map with a colour bar. Values beyond the
// colour range are drawn in the end colours, hatched, and counted under the map with the true
// extreme (ClippingOf); the colour bar shows a triangle at each end that has such values.
struct MapPanel {
  std::string title;           // above the map, e.g. "Design mean sphere"
  std::string unit;            // shown on the colour bar, e.g. "D" or "µm"
  const Mesh* mesh = nullptr;  // the map's geometry: vertex x, y in mm (design frame)
  std::vector<double> values;  // one per mesh vertex; NaN leaves a hole
  ValueRange range;            // colour scale; values outside get the end colours, hatched
  Palette palette = Palette::kViridis;
  double iso_step = 0.0;       // iso-lines every iso_step units (IsoLineStep); 0 draws none.
                               // They are traced on the field smoothed over about half a mesh edge
  std::vector<double> marks;   // values marked across the colour bar (tolerance limits)
  std::vector<MapMark> points;  // places marked on the map (reference points and their zones)
  double noise = 0.0;  // the values' noise, 1 sigma, same unit (0: exact). Iso-lines are left out
                       // where the field changes by less than 2 noise per mm: their place there
                       // would be uncertain by more than half a mm, the noise's, not the surface's
  std::vector<Vec2> flagged_mm{};  // points drawn as small crosses (outliers), x, y in mm
  std::string flagged_label{};     // what the crosses are, for the legend under the map ("outlier")
  // When the mesh holds a subset of the points: what the scale leaves out of ALL of them (the
  // hatching note counts those), and a line saying which subset is drawn. Empty: from `values`.
  std::optional<RangeClipping> clipping{};
  std::string subset_note{};
  // A closed outline (x, y in mm, the mesh's frame) the map is drawn inside, exactly (no staircase
  // of the mesh's cells): pixels outside it are left blank, and pixels inside it that no triangle
  // covers, within `clip_fill_mm` of one that does, take the nearest drawn value. Empty: none.
  std::vector<Vec2> clip_mm{};
  double clip_fill_mm = 0.0;
  bool mm_axes = false;  // x and y axes in mm along the map's bottom and left edges
  // A closed outline drawn over the map (x, y in mm; the edged lens's, issue 30); empty: none.
  std::vector<Vec2> outline_mm{};
};

// A histogram of values with optional marks (tolerance limits), bars outlined, a count axis on
// the left, and the values beyond its range counted under it (they fall into the end bins).
struct HistogramPanel {
  std::string title;
  std::string unit;
  std::vector<double> values;  // NaN ignored
  ValueRange range;            // horizontal axis; values outside fall into the end bins
  int bins = 40;
  Palette palette = Palette::kDiverging;  // bars coloured by their value
  std::vector<double> marks;
};

// Rows of "label  value" text. A label or value too wide for its column is wrapped; rows that do
// not fit the cell are drawn smaller, and any that still do not fit are counted in a last line.
struct TextPanel {
  std::string title;
  std::vector<std::pair<std::string, std::string>> rows;
};

// A picture rendered elsewhere (a table, a profile plot), scaled down to fit the cell.
struct ImagePanel {
  std::string title;
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;  // width * height * 3, R G B per pixel, rows top to bottom
  std::vector<TextRun> text{};  // the picture's text (Image::text), placed with it on the page
  int columns = 1;  // cells it spans side by side (a wide table drawn at the page's text size);
                    // it starts a new row where the rest of its row is narrower
};

// The named Zernike terms of the form as bars (reports/zernike_chart.h).
struct ZernikePanel {
  ZernikeChart chart;
};

// The lens's placement against its fixture (reports/placement_panel.h).
struct PlacementPanel {
  PlacementPanelData data;
};

using Panel =
    std::variant<MapPanel, HistogramPanel, TextPanel, ImagePanel, ZernikePanel, PlacementPanel>;

struct Page {
  std::string title;                      // large text in the header band (shrunk to fit)
  std::vector<std::string> header_lines;  // smaller lines under the title (wrapped to fit)
  Rgb header_color{60, 60, 60};           // band colour (the verdict's colour on a check)
  std::vector<Panel> panels;              // laid out row by row (an ImagePanel may span cells)
  int columns = 3;                        // cells per row
  int panel_px = 520;                     // width and height of one panel cell, pixels
};

// Where RenderPage puts a panel: its cell's column and row, how many columns it spans, and the
// row's top (pixels under the header) and height.
struct PanelPlace {
  int column = 0, row = 0, span = 1;
  int y = 0, height = 0;
};
// The places of the page's panels in order: row by row, a panel that spans more columns than its
// row has left starting the next row. A row is panel_px high, or where it holds pictures only
// (ImagePanel), as high as its tallest picture drawn (a wide table leaves no blank cell below).
std::vector<PanelPlace> PanelPlaces(const Page& page);

// What `range` leaves out of `values`.
RangeClipping ClippingOf(const std::vector<double>& values, const ValueRange& range);

// Renders the page: its pixels, to be written as PNG (WritePngFile) and PDF (WritePdfFile)
// through RowsOf, and the text drawn on them (Image::text: the header, the panels' titles, rows
// and labels, an image panel's text), which RowsOf passes on for the PDF's text layer. Throws InvalidInputError for an inconsistent panel (map values not matching the
// mesh).
Image RenderPage(const Page& page);
// The image's rows for the PNG and PDF writers, with its text (the PNG carries it to
// EncodePdfOfPng in a chunk of its own).
PixelRows RowsOf(const Image& image);

// Renders and writes the page as PNG. Throws InvalidInputError for an inconsistent panel (map
// values not matching the mesh) and IoError if the file cannot be written.
void WritePagePng(const Page& page, const std::filesystem::path& png_path);

// Writes the map alone (no title, colour bar or scale) as a size_px square PNG: the thumbnail a
// batch index shows per lens. Throws InvalidInputError for an inconsistent panel or a size outside
// 16..4096 px, IoError if the file cannot be written.
void WriteMapThumbnailPng(const MapPanel& panel, int size_px, const std::filesystem::path& png_path);

}  // namespace lensqc::reports
