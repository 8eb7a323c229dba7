#pragma once
// Text for the report: HTML escaping and locale-independent numbers.

#include <string>
#include <string_view>

namespace lprcal::report_internal {

// Escapes & < > " ' so that `text` from any input is inert in element
// content and in quoted attribute values. Control characters other than tab
// and newline become U+FFFD: they have no place in a report and some are not
// allowed in HTML at all.
std::string escape(std::string_view text);

// `value` with `decimals` decimals, a decimal point whatever the locale;
// `missing` for NaN or infinity.
std::string fixed(double value, int decimals, std::string_view missing = "\u2013");

// Seconds since 1970 as "2024-05-14 09:30:00 UTC"; "" for a value <= 0.
std::string utc_time(double unix_seconds);

}  // namespace lprcal::report_internal
