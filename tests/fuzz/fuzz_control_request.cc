// The control protocol (docs/control.md): one request line through
// control_reply_for_line, the function ControlServer runs on every line a
// client sends, and the reply through control_reply_text, as it goes on the
// wire. The handler stands in for the daemon's: it reads the request's fields
// with checked types, parses an import's CSV as the daemon does, and echoes
// the request so every byte of it reaches the reply.
//
// Properties: every non-blank line gets exactly one reply, which is one line
// of JSON, an object with "v": 1 and a boolean "ok"; a refusal carries an
// "error" string.

#include <nlohmann/json.hpp>

#include "control_server.h"
#include "fuzz_target.h"
#include "lprcal/io.h"

namespace {

nlohmann::json fuzz_handler(const nlohmann::json& request, const lprcal::ControlPeer&) {
  const std::string cmd = request["cmd"].get<std::string>();
  if (cmd == "import") {
    // As Daemon::cmd_import: a type error or an InputError becomes the reply.
    const std::string csv = request.value("csv", std::string());
    const lprcal::Drive drive = lprcal::parse_drive_csv(csv, request.value("source", "fuzz.csv"));
    return {{"ok", true}, {"ranges", drive.ranges.size()}};
  }
  if (cmd == "table") {
    const std::int64_t calibration = request.value("calibration", std::int64_t{0});
    return {{"ok", true}, {"calibration", calibration}};
  }
  return {{"ok", true}, {"echo", request}};
}

}  // namespace

LPRCAL_FUZZ_TARGET(control_request) {
  using lprcal::fuzz::fuzz_check;
  // One line, as the server splits them: the part before the first newline.
  std::string line = lprcal::fuzz::as_text(data, size);
  line = line.substr(0, line.find('\n'));
  const std::optional<nlohmann::json> reply =
      lprcal::control_reply_for_line(line, fuzz_handler, lprcal::ControlPeer{});
  if (!reply) {
    fuzz_check(line.empty() || line == "\r", "only a blank line goes unanswered");
    return 0;
  }
  const std::string text = lprcal::control_reply_text(*reply);
  fuzz_check(!text.empty() && text.back() == '\n' && text.find('\n') == text.size() - 1,
             "a reply is one line");
  nlohmann::json parsed;
  try {
    parsed = nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error&) {
    fuzz_check(false, "a reply is valid JSON");
  }
  fuzz_check(parsed.is_object(), "a reply is an object");
  fuzz_check(parsed.value("v", 0) == lprcal::kControlProtocolVersion, "a reply carries v 1");
  fuzz_check(parsed.contains("ok") && parsed["ok"].is_boolean(), "a reply carries ok");
  if (!parsed["ok"].get<bool>()) {
    fuzz_check(parsed.contains("error") && parsed["error"].is_string(),
               "a refusal carries an error message");
  }
  return 0;
}
