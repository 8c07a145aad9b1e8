# Every third-party package lensqc uses is found here, and nowhere else. All come from Debian 12
# packages (scripts/install-deps.sh installs them).

# Eigen before CGAL: CGAL ships an old FindEigen3 module without the Eigen3::Eigen target.
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Threads REQUIRED)

# Debian's OpenCASCADE 7.6 config needs the visualisation and OCAF dev packages to be installed too;
# without COMPONENTS it then works and we link the TK* libraries we use by name.
find_package(OpenCASCADE REQUIRED)

find_package(CGAL 5.5 REQUIRED)
# OpenCV draws the report pages (core, imgproc); PNG files are written with libpng. Debian's
# imgcodecs pulls GDAL, GDCM, poppler, HDF5 and more: about 130 shared libraries loaded by every
# lensqc process for nothing.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc)
find_package(PNG REQUIRED)
find_package(NLopt REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(OpenSSL REQUIRED)  # SHA-256 of input files
find_package(PkgConfig REQUIRED)
pkg_check_modules(EPOXY REQUIRED IMPORTED_TARGET epoxy)
# libpq (Debian's libpq-dev): the history in a PostgreSQL database shared by many stations.
pkg_check_modules(LIBPQ REQUIRED IMPORTED_TARGET libpq)

if(LENSQC_BUILD_TESTS)
  find_package(GTest REQUIRED)
endif()

# nanoflann (header only, Debian's libnanoflann-dev) for k-nearest-neighbour queries.
find_path(NANOFLANN_INCLUDE_DIR nanoflann.hpp REQUIRED)
add_library(lensqc_nanoflann INTERFACE)
target_include_directories(lensqc_nanoflann SYSTEM INTERFACE ${NANOFLANN_INCLUDE_DIR})
