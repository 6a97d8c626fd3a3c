// Reading the shared test vectors (tests/vectors/*.json, one JSON object a
// line after a header line), which the Python tests read too.
#pragma once

#include <doctest/doctest.h>

#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace htetro {
namespace test {

// The file's first line: its format and the parameters its cases were made with.
inline nlohmann::json vector_header(const char* relative_path) {
  std::ifstream file(std::string(HTETRO_SOURCE_DIR "/") + relative_path);
  REQUIRE(file.good());
  std::string line;
  std::getline(file, line);
  return nlohmann::json::parse(line);
}

// Every case whose "kind" is kind; a file without one fails the test.
inline std::vector<nlohmann::json> vectors_of_kind(const char* relative_path, const char* kind) {
  std::ifstream file(std::string(HTETRO_SOURCE_DIR "/") + relative_path);
  REQUIRE(file.good());
  std::vector<nlohmann::json> out;
  std::string line;
  std::getline(file, line);  // the header
  while (std::getline(file, line)) {
    nlohmann::json j = nlohmann::json::parse(line);
    if (j["kind"] == kind) out.push_back(j);
  }
  REQUIRE(!out.empty());
  return out;
}

}  // namespace test
}  // namespace htetro
