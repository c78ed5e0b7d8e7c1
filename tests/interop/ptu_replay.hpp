#pragma once
// Plays a scripted client conversation (ptu_conversation.hpp) against a running r2dsim's PTU:
// over its TCP port or its pty, with the client's own reads, timeouts and checks. POSIX sockets
// and termios only (no Asio): the player must not share the transport code it judges.

#include "ptu_conversation.hpp"

#include <chrono>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::interop::ptu {

/// Where the PTU is: a TCP host and port, or a pty path.
struct Endpoint {
    Transport transport = Transport::tcp;
    std::string host = "127.0.0.1";
    std::uint16_t port = 0;
    std::string pty_path;
};

/// Parses "tcp:HOST:PORT" or "pty:PATH". Throws std::invalid_argument with the text otherwise.
Endpoint parse_endpoint(std::string_view text);

struct PlayOptions {
    /// How long a `timeout none` read (a client that blocks for ever) waits before the player
    /// gives up and fails the step.
    std::chrono::milliseconds unlimited_cap{30000};
};

/// What a replay did. `failure` is empty when every step passed; otherwise it names the step
/// (file:line, its text and its source), why the client would reject what came, and what came
/// (escaped). `transcript` lists every write and read with its time since the start.
struct PlayResult {
    bool passed = true;
    std::string failure;
    std::string transcript;
    int steps_run = 0;
    double seconds = 0.0;
};

/// Plays the steps whose conditions hold on `endpoint.transport`. Never throws for what the
/// simulator sends or fails to send; a link that cannot be opened fails the `connect` step.
PlayResult play(const Conversation& conv, const Endpoint& endpoint, const PlayOptions& options = {});

/// `toml` (an r2dsim configuration) with each "key = value" of `overrides` set in its [ptu]
/// table: an existing assignment of the key there is replaced, a new one added after `[ptu]`.
/// Throws std::invalid_argument when the text has no [ptu] table or an override has no '='.
std::string with_ptu_overrides(std::string_view toml, const std::vector<std::string>& overrides);

}  // namespace r2d::interop::ptu
