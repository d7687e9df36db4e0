#pragma once
// The schema's name alone, for a settings header that declares its library's schema without
// pulling yaml-cpp into every file that includes it (core/config.hpp defines it).
namespace lungplan::config {
template <class Root>
class Schema;
}  // namespace lungplan::config
