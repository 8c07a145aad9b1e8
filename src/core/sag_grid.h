// A surface as a regular grid of sag values, and its lab surface file: the surface records of The
// Vision Council's Data Communication Standard (DCS), "SDF" files.
//
// File (one record per line, "LABEL=fields", fields separated by ';'):
//   SURFMT=1;<eye R|L>;<surface>;<columns>;<rows>;<width mm>;<height mm>
//   ZZ=<z>;<z>;...;<z>        one record per grid row, `columns` values, `?` for an unknown point
// Conventions lensqc chose where the public text leaves them open (docs/form.md):
// - Origin: the grid is centred on the design origin; node (c, r) lies at
//     x = -width / 2 + c * width / (columns - 1),   y = +height / 2 - r * height / (rows - 1),
//   so columns run from -x to +x and the FIRST ZZ record is the top row (+y), rows going to -y, as
//   the surface is seen from +z (the measured side).
// - Sag sign: a value is the design frame's z of the surface at that (x, y), mm (+z towards the
//   measured side; a convex front surface with its apex at the origin has negative values off the
//   apex).
// - SURFMT's first field (the format) is 1, sag values in ZZ records; a reader accepts only 1.
//   Fields after the seventh are kept neither by the reader nor written. Other records (DZX, DZY,
//   DZXY slopes and any other DCS label) are ignored by the reader and not written.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace lensqc {

struct SagGrid {
  int columns = 0;            // nodes along x (>= 2)
  int rows = 0;               // nodes along y (>= 2)
  double width_mm = 0;        // total x extent, first to last column (> 0)
  double height_mm = 0;       // total y extent, first to last row (> 0)
  std::string eye = "R";      // "R" or "L"
  std::string surface = "F";  // DCS surface letter: "F" front, "B" back (any one token)
  std::vector<double> z_mm;   // rows * columns, row-major, row 0 at +y; NaN where unknown ('?')

  double X(int column) const { return -0.5 * width_mm + column * width_mm / (columns - 1); }
  double Y(int row) const { return 0.5 * height_mm - row * height_mm / (rows - 1); }
  double& At(int column, int row) { return z_mm[static_cast<size_t>(row) * columns + column]; }
  double At(int column, int row) const { return z_mm[static_cast<size_t>(row) * columns + column]; }
  // Number of known (finite) nodes.
  size_t KnownCount() const;
  // Throws InvalidInputError (prefixed by `where`) if sizes, extents, eye or surface are invalid.
  void Validate(const std::string& where = "sag grid") const;
};

struct SagGridWriteOptions {
  int decimals = 6;  // digits after the decimal point of each z in mm (6: 1 nm), 0..9
};

// The file's text. Throws InvalidInputError if the grid is invalid.
std::string FormatSagGrid(const SagGrid& grid, const SagGridWriteOptions& options = {});
// Writes it atomically. Throws InvalidInputError for an invalid grid, IoError if it cannot be
// written.
void WriteSagGrid(const SagGrid& grid,
                  const std::filesystem::path& path,
                  const SagGridWriteOptions& options = {});

// Parses the text (a UTF-8 byte order mark and CRLF line ends accepted). Strict: a missing or
// repeated SURFMT, a ZZ record before it, a field that is not a number or '?', a record with the
// wrong number of values, more or fewer ZZ records than rows, a grid wider or higher than 1000 mm
// (a file in micrometres), or a line without '=' is an InvalidInputError "WHERE:LINE: what is
// wrong".
SagGrid ParseSagGrid(const std::string& text, const std::string& where);
// Reads a file. Throws IoError if it is missing or unreadable, InvalidInputError as ParseSagGrid.
SagGrid ReadSagGrid(const std::filesystem::path& path);

}  // namespace lensqc
