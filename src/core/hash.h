// The one 64-bit integer hash of the project's open-addressing tables (the point reader's
// duplicate cells, the scan registration's voxels).
#pragma once

#include <cstdint>

namespace lensqc {

// MurmurHash3's 64-bit finaliser (fmix64): every input bit moves every output bit.
inline uint64_t Fmix64(uint64_t k) {
  k ^= k >> 33;
  k *= 0xff51afd7ed558ccdULL;
  k ^= k >> 33;
  k *= 0xc4ceb9fe1a85ec53ULL;
  k ^= k >> 33;
  return k;
}

}  // namespace lensqc
