// Deterministic uniform floats for the native tests: the same sequence on every
// libc and compiler (a linear congruential generator, not <random>'s
// distributions, whose output the standard leaves to the library).
#pragma once

#include <stdint.h>

struct Lcg {
  uint32_t x = 20261213u;
  // The state after n draws is fixed by the seed, so a test's cases are the same on every run.
  uint32_t next() {
    x = x * 1664525u + 1013904223u;
    return x;
  }
  // lo .. hi from the top 24 bits (exact in a float).
  float uniform(float lo, float hi) { return lo + (hi - lo) * static_cast<float>(next() >> 8) / 16777216.0f; }
};
