#pragma once
// Where an artifact came from, written into the file itself, so that a file copied out of its
// workspace keeps the tool, version, stage and settings that made it: JSON files carry it as their
// "provenance" object, NIfTI files as a header extension (code 6, text: the same object), OBJ and
// PLY files as a comment line and GLB files in the glTF asset's extras (docs/pipeline.md).
#include <filesystem>
#include <optional>
#include <string>

#include "core/json.hpp"

namespace lungplan {

struct Provenance {
  std::string stage;               // the stage that wrote the file
  std::string fingerprint;         // the stage's fingerprint, as its manifest records it
  json settings = json::object();  // the stage's settings, key by key
  // The artifacts of stages before it that were edited by hand and adopted (`lungplan adopt`),
  // which this file was built on: [{"file", "stage", "adopted_at"}]; empty for most files.
  json hand_edits = json::array();

  bool empty() const { return stage.empty(); }
  // {"tool": "lungplan", "version": ..., "stage": ..., "fingerprint": ..., "settings": {...}}, and
  // "built_on_hand_edits": [...] when there are any.
  json to_json() const;
};

// `j` with its "provenance" object (unchanged when p is empty).
json stamped(json j, const Provenance& p);

}  // namespace lungplan
