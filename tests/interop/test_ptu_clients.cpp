// Public PTU-D48E clients, replayed: each file in tests/interop/ptu_clients/ is the normal
// sequence of one client written and run against real units (what it sends, how it frames and
// reads replies, its timeouts, the reply shapes it accepts, the checks it makes on values), and
// each is played here against a freshly started r2dsim with the rig's default configuration
// (config/sim/rig.toml), with no command beforehand to put the unit in a state. One fresh
// simulator per conversation and transport.
//
// One file against a running r2dsim, by hand:
//   R2D_PTU_CONV=tests/interop/ptu_clients/panthyr.conv R2D_PTU_TARGET=tcp:127.0.0.1:4000
//     build/tests/interop/test_ptu_clients "[.replay]"   (both lines one command)
// Without R2D_PTU_TARGET the file is played against a fresh r2dsim on each of its transports.

#include "ptu_conversation.hpp"
#include "ptu_replay.hpp"
#include "temp_dir.hpp"

#include "support/sim_process.hpp"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <set>
#include <sstream>
#include <utility>

#ifndef R2DSIM_PATH
#error "R2DSIM_PATH must name the r2dsim executable"
#endif
#ifndef R2D_RIG_CONFIG
#error "R2D_RIG_CONFIG must name config/sim/rig.toml"
#endif
#ifndef R2D_PTU_CLIENTS_DIR
#error "R2D_PTU_CLIENTS_DIR must name tests/interop/ptu_clients"
#endif

namespace {

namespace ptu = r2d::interop::ptu;
using ptu::Transport;
using r2d::test_support::SimProcess;

std::string read_text(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw std::runtime_error("cannot read " + path);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
}

/// A fresh r2dsim: the rig's default configuration (with the conversation's [ptu] overrides, if
/// it has any), the UTM on a pty only, the PTU on TCP 127.0.0.1:0 (a free port, so that no fixed
/// port is used) and, for a pty conversation, on a pty as well.
class FreshSim {
public:
    FreshSim(const ptu::Conversation& conv, Transport t) {
        std::string config = R2D_RIG_CONFIG;
        if (!conv.config.empty()) {
            config = (dir_.path / "rig.toml").string();
            std::ofstream(config) << ptu::with_ptu_overrides(read_text(R2D_RIG_CONFIG), conv.config);
        }
        std::vector<std::string> args{"--config", config, "--no-tcp", "--pty", (dir_.path / "utm").string(),
                                      "--ptu-tcp", "127.0.0.1:0", "--log-level", "warn"};
        if (t == Transport::pty) args.insert(args.end(), {"--ptu-pty", (dir_.path / "ptu").string()});
        sim_ = std::make_unique<SimProcess>(R2DSIM_PATH, args);
        endpoint_.transport = t;
        if (t == Transport::pty) {
            endpoint_.pty_path = sim_->ready().field("ptu_pty");
        } else {
            endpoint_ = ptu::parse_endpoint("tcp:" + sim_->ready().field("ptu_tcp"));
        }
    }
    [[nodiscard]] const ptu::Endpoint& endpoint() const { return endpoint_; }

private:
    r2d::interop::TempDir dir_;
    std::unique_ptr<SimProcess> sim_;
    ptu::Endpoint endpoint_;
};

ptu::Conversation load(const std::string& file) { return ptu::load_conversation(std::string(R2D_PTU_CLIENTS_DIR) + "/" + file); }

void report(const ptu::Conversation& conv, const ptu::PlayResult& r, const ptu::Endpoint& e) {
    std::cerr << "[ptu_clients] " << conv.name << " over " << ptu::transport_name(e.transport) << ": " << r.steps_run
              << " steps in " << r.seconds << " s, " << (r.passed ? "passed" : "FAILED") << '\n';
}

/// Plays `file` on `t` against a fresh simulator and fails the test with the player's report.
void replay_passes(const std::string& file, Transport t) {
    const ptu::Conversation conv = load(file);
    REQUIRE(std::find(conv.transports.begin(), conv.transports.end(), t) != conv.transports.end());
    const FreshSim sim(conv, t);
    const ptu::PlayResult r = ptu::play(conv, sim.endpoint());
    report(conv, r, sim.endpoint());
    // The report again on stderr, unwrapped, with the whole conversation.
    if (!r.passed) std::cerr << r.failure << "  the whole conversation:\n" << r.transcript;
    if (!r.passed) FAIL(r.failure);
    SUCCEED(conv.client << ": " << r.steps_run << " steps");
}

/// Every (file, transport) pair some test case below replays.
const std::vector<std::pair<std::string, Transport>> kReplays{
    {"panthyr.conv", Transport::tcp},   {"hmorris.conv", Transport::pty},   {"ptufree.conv", Transport::pty},
    {"ptufree_pd.conv", Transport::pty}, {"ros_noetic.conv", Transport::tcp}, {"ros_noetic.conv", Transport::pty},
    {"ros2.conv", Transport::tcp},      {"ros2.conv", Transport::pty},
};

}  // namespace

TEST_CASE("PANTHYR (a real D48E's client) over TCP", "[ptu_clients]") { replay_passes("panthyr.conv", Transport::tcp); }
TEST_CASE("flirptu (HMORRIS) over the pty", "[ptu_clients]") { replay_passes("hmorris.conv", Transport::pty); }
TEST_CASE("PTUFree: start and self-test over the pty", "[ptu_clients]") { replay_passes("ptufree.conv", Transport::pty); }
TEST_CASE("PTUFree: PD adds to the current speed (pd_adds_to = current) over the pty", "[ptu_clients]") {
    replay_passes("ptufree_pd.conv", Transport::pty);
}
TEST_CASE("ROS noetic flir_ptu over TCP", "[ptu_clients]") { replay_passes("ros_noetic.conv", Transport::tcp); }
TEST_CASE("ROS noetic flir_ptu over the pty", "[ptu_clients]") { replay_passes("ros_noetic.conv", Transport::pty); }
TEST_CASE("ROS 2 flir_ptu over TCP", "[ptu_clients]") { replay_passes("ros2.conv", Transport::tcp); }
TEST_CASE("ROS 2 flir_ptu over the pty", "[ptu_clients]") { replay_passes("ros2.conv", Transport::pty); }

TEST_CASE("every conversation file parses and each of its transports is replayed above", "[ptu_clients][format]") {
    std::set<std::pair<std::string, Transport>> in_files;
    for (const auto& entry : std::filesystem::directory_iterator(R2D_PTU_CLIENTS_DIR)) {
        if (entry.path().extension() != ".conv") continue;
        const ptu::Conversation conv = ptu::load_conversation(entry.path().string());
        INFO(conv.name);
        CHECK(!conv.client.empty());
        for (const ptu::Step& s : conv.steps) CHECK(!s.source.empty());
        for (const Transport t : conv.transports) in_files.emplace(entry.path().filename().string(), t);
    }
    const std::set<std::pair<std::string, Transport>> replayed(kReplays.begin(), kReplays.end());
    CHECK(in_files == replayed);
}

TEST_CASE("a malformed conversation is refused with its file, line and problem", "[ptu_clients][format]") {
    const std::string head = "client X\ntransports tcp\n";
    const std::vector<std::pair<std::string, std::string>> cases{
        {"transports tcp\nconnect -- s\n", "x.conv:1: no 'client' line"},
        {"client X\nconnect -- s\n", "x.conv:1: no 'transports' line"},
        {head + "connect\n", "x.conv:3: 'connect' has no '-- source'"},
        {head + "frobnicate -- s\n", "x.conv:3: unknown step 'frobnicate'"},
        {head + "send ED -- s\n", "x.conv:3: send: expected a quoted string"},
        {head + "send \"ED\\q\" -- s\n", "x.conv:3: unknown escape \\q"},
        {head + "send \"ED -- s\n", "x.conv:3: a quoted string is not closed"},
        {head + "sleep 5 -- s\n", "x.conv:3: sleep: sleep: expected a duration like 600ms or 2s, got '5'"},
        {head + "read_line \"\\n\" -- s\n", "x.conv:3: read_line: expected 'timeout DURATION' or 'idle DURATION'"},
        {head + "read_framed \"\\n\" \"\\r\\n\" idle 2s -- s\n", "x.conv:3: read_framed: read_framed needs 'timeout DURATION'"},
        {head + "value py_float -- s\n", "x.conv:3: value: expected the rule's offset or index"},
        {head + "value digit_span_long in [0,300 -- s\n", "x.conv:3: value: expected a range like [0,300) or (-350,0]"},
        {head + "value nonsense -- s\n", "x.conv:3: value: unknown value rule 'nonsense'"},
        {head + "transports udp\n", "x.conv:3: transports: expected tcp or pty, got 'udp'"},
        {head + "define m A\n  send \"$A\" -- s\nend\nm -- s\n", "x.conv:6: macro 'm' takes 1 argument(s), got 0"},
        {head + "define m A\n  sned \"$A\" -- s\nend\nm \"x\" -- s\n", "x.conv:4: in 'm \"x\"': unknown step 'sned'"},
        {head + "define m A\n  send \"$A\" -- s\n", "x.conv:3: macro 'm' has no 'end'"},
        {head + "[tcp connect -- s\n", "x.conv:3: a '[' condition list is not closed"},
        {head, "x.conv:1: no steps"},
    };
    for (const auto& [text, message] : cases) {
        INFO(text);
        CHECK_THROWS_WITH(ptu::parse_conversation(text, "x.conv"), Catch::Matchers::StartsWith(message));
    }
}

TEST_CASE("macros expand with their arguments, conditions and sources", "[ptu_clients][format]") {
    const ptu::Conversation c = ptu::parse_conversation(
        "client X\ntransports tcp pty\n"
        "define cmd CMD\n  send \"$CMD\\r\" -- sends with CR\n  [echo] drop_sent -- strips the echo\nend\n"
        "[pty] cmd \"PP \" -- first\n",
        "m.conv");
    REQUIRE(c.steps.size() == 2);
    CHECK(c.steps[0].strings == std::vector<std::string>{"PP \r"});
    CHECK(c.steps[0].conditions == std::vector<std::string>{"pty"});
    CHECK(c.steps[1].conditions == std::vector<std::string>{"pty", "echo"});
    CHECK(c.steps[0].source == "first | sends with CR");
    CHECK(c.steps[0].line == 7);
    CHECK(c.steps[0].body_line == 4);
    CHECK(c.steps[0].text == "[pty] cmd \"PP \" > send \"PP \\r\"");
}

TEST_CASE("[ptu] overrides replace a key of the table or are added to it", "[ptu_clients][format]") {
    const std::string toml = "seed = 1\n[ptu]\necho = true\n[other]\necho = 3\n";
    CHECK(ptu::with_ptu_overrides(toml, {"echo = false"}) == "seed = 1\n[ptu]\necho = false\n[other]\necho = 3\n");
    CHECK(ptu::with_ptu_overrides(toml, {"pd_adds_to = \"current\""}) ==
          "seed = 1\n[ptu]\npd_adds_to = \"current\"\necho = true\n[other]\necho = 3\n");
    CHECK_THROWS_WITH(ptu::with_ptu_overrides("seed = 1\n", {"a = 1"}), "the configuration has no [ptu] table");
    CHECK_THROWS_WITH(ptu::with_ptu_overrides(toml, {"a"}), "override without '=': a");
}

TEST_CASE("a conversation the simulator does not meet fails with its step, the bytes and the reason", "[ptu_clients]") {
    const ptu::Conversation conv = ptu::parse_conversation(
        "client SELFTEST\ntransports tcp\n"
        "connect -- test\nsleep 200ms -- test\nflush -- test\n"
        "send \"PR \" -- test\nread_line \"\\n\" timeout 2s -- test\n"
        "expect_eq \"* 1.0\\r\\n\" -- a resolution no D48E has\n",
        "selftest.conv");
    const FreshSim sim(conv, Transport::tcp);
    const ptu::PlayResult r = ptu::play(conv, sim.endpoint());
    INFO(r.failure << r.transcript);
    CHECK(!r.passed);
    CHECK_THAT(r.failure, Catch::Matchers::StartsWith("selftest.conv:8 [tcp] expect_eq \"* 1.0\\r\\n\""));
    CHECK_THAT(r.failure, Catch::Matchers::Contains("SELFTEST would reject this: the reply \""));
    CHECK_THAT(r.failure, Catch::Matchers::Contains("is not \"* 1.0\\r\\n\""));
    CHECK_THAT(r.failure, Catch::Matchers::Contains("source: a resolution no D48E has"));
    CHECK_THAT(r.transcript, Catch::Matchers::Contains("sent     \"PR \""));
}

TEST_CASE("replay the conversation named by R2D_PTU_CONV", "[.replay]") {
    const char* file = std::getenv("R2D_PTU_CONV");
    if (file == nullptr) FAIL("set R2D_PTU_CONV to a .conv file (and R2D_PTU_TARGET to tcp:HOST:PORT or pty:PATH)");
    const ptu::Conversation conv = ptu::load_conversation(file);
    const auto show = [&](const ptu::Endpoint& e) {
        const ptu::PlayResult r = ptu::play(conv, e);
        report(conv, r, e);
        std::cout << r.transcript;
        if (!r.passed) FAIL_CHECK(r.failure);
    };
    if (const char* target = std::getenv("R2D_PTU_TARGET")) {
        show(ptu::parse_endpoint(target));
        return;
    }
    for (const Transport t : conv.transports) {
        const FreshSim sim(conv, t);
        show(sim.endpoint());
    }
}
