// One table of names per enum gives both its ToString and its Parse, so a name is written
// once and the two can never disagree.
#pragma once

#include <cstddef>
#include <stdexcept>
#include <string>

namespace endocp {

template <class E>
struct EnumName {
  E value;
  const char* name;
};

// The name of `value` in `names`, or "unknown".
template <class E, size_t N>
const char* NameOf(E value, const EnumName<E> (&names)[N]) {
  for (const EnumName<E>& n : names)
    if (n.value == value) return n.name;
  return "unknown";
}

// The value named `name`; std::invalid_argument "unknown <what> '<name>' (available: …)".
template <class E, size_t N>
E ValueNamed(const std::string& name, const EnumName<E> (&names)[N], const char* what) {
  std::string available;
  for (const EnumName<E>& n : names) {
    if (name == n.name) return n.value;
    available += (available.empty() ? "" : ", ") + std::string(n.name);
  }
  throw std::invalid_argument("unknown " + std::string(what) + " '" + name +
                              "' (available: " + available + ")");
}

}  // namespace endocp
