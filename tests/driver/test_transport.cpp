// Transports against real file descriptors: a pty pair for the serial port, loopback sockets for
// TCP, files for the byte log and its replay.
#include "scripted_sensor.hpp"

#include "r2d/transport/bytelog.hpp"
#include "r2d/transport/recorder.hpp"
#include "r2d/transport/replay.hpp"
#include "r2d/transport/serial.hpp"
#include "r2d/transport/tcp.hpp"

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/write.hpp>
#include <catch2/catch.hpp>

#include <cerrno>
#include <cstdio>
#include <thread>
#include <utility>
#include <vector>
#include <fcntl.h>
#include <poll.h>
#include <termios.h>
#include <unistd.h>

using namespace r2d::transport;
// r2d::Error (the project's Result error) is in scope too where a unity batch adds "using namespace r2d".
using TransportError = r2d::transport::Error;
using r2d::test::TempPath;
namespace asio = boost::asio;

namespace {

/// A pty pair; the slave path is what a SerialTransport opens.
struct Pty {
    int master = -1;
    std::string slave;
    Pty() {
        master = ::posix_openpt(O_RDWR | O_NOCTTY);
        REQUIRE(master >= 0);
        REQUIRE(::grantpt(master) == 0);
        REQUIRE(::unlockpt(master) == 0);
        slave = ::ptsname(master);
    }
    ~Pty() { close_master(); }
    void close_master() {
        if (master >= 0) ::close(master);
        master = -1;
    }
    void write_all(std::string_view s) const {
        REQUIRE(::write(master, s.data(), s.size()) == static_cast<ssize_t>(s.size()));
    }
    std::string read_some(int timeout_ms = 5000) const {
        pollfd p{master, POLLIN, 0};
        if (::poll(&p, 1, timeout_ms) <= 0) return {};
        char buf[256];
        const ssize_t n = ::read(master, buf, sizeof buf);
        return n > 0 ? std::string(buf, static_cast<std::size_t>(n)) : std::string();
    }
};

/// Runs `io` until `flag` is set or 5 s pass.
bool run_until(asio::io_context& io, const bool& flag, std::chrono::milliseconds limit = std::chrono::seconds(5)) {
    const auto end = std::chrono::steady_clock::now() + limit;
    io.restart();
    while (!flag && std::chrono::steady_clock::now() < end) {
        io.run_for(std::chrono::milliseconds(5));
        if (io.stopped()) io.restart();
    }
    return flag;
}

}  // namespace

TEST_CASE("byte log round trip and format", "[transport][bytelog]") {
    TempPath p("r2d-bytelog");
    {
        ByteLogWriter w;
        REQUIRE(w.open(p.str(), "desc"));
        REQUIRE(w.append(1, RecordKind::open, "serial /dev/x"));
        REQUIRE(w.append(0x0102030405060708, RecordKind::tx, "QT\n"));
        REQUIRE(w.append(3, RecordKind::rx, std::string("\0\xff\n", 3)));
        REQUIRE(w.append(4, RecordKind::close, ""));
        CHECK(w.records_written() == 4);
    }
    // The documented layout, byte for byte (docs/bytelog.md).
    std::FILE* f = std::fopen(p.str().c_str(), "rb");
    REQUIRE(f);
    unsigned char raw[128];
    const std::size_t n = std::fread(raw, 1, sizeof raw, f);
    std::fclose(f);
    REQUIRE(n == 12 + 4 + (13 + 13) + (13 + 3) + (13 + 3) + 13);
    CHECK(std::string(reinterpret_cast<char*>(raw), 8) == "R2DBYTES");
    CHECK(raw[8] == 1);   // version, little-endian u16
    CHECK(raw[9] == 0);
    CHECK(raw[10] == 4);  // description length
    CHECK(std::string(reinterpret_cast<char*>(raw + 12), 4) == "desc");
    const unsigned char* tx = raw + 16 + 13 + 13;
    CHECK(tx[0] == 0x08);  // u64 host_ns little-endian
    CHECK(tx[7] == 0x01);
    CHECK(tx[8] == 1);     // kind tx
    CHECK(tx[9] == 3);     // u32 length little-endian
    CHECK(tx[10] == 0);

    ByteLogReader r;
    REQUIRE(r.open(p.str()));
    CHECK(r.description() == "desc");
    ByteLogRecord rec;
    REQUIRE(r.next(rec) == ByteLogReader::Next::record);
    CHECK(rec.kind == RecordKind::open);
    CHECK(rec.bytes == "serial /dev/x");
    REQUIRE(r.next(rec) == ByteLogReader::Next::record);
    CHECK(rec.host_ns == 0x0102030405060708);
    CHECK(rec.bytes == "QT\n");
    REQUIRE(r.next(rec) == ByteLogReader::Next::record);
    CHECK(rec.bytes == std::string("\0\xff\n", 3));
    REQUIRE(r.next(rec) == ByteLogReader::Next::record);
    CHECK(rec.kind == RecordKind::close);
    CHECK(r.next(rec) == ByteLogReader::Next::end);
}

TEST_CASE("byte log reader rejects damaged files with a clear error", "[transport][bytelog]") {
    TempPath p("r2d-bytelog-bad");
    auto write_file = [&](const std::string& bytes) {
        std::FILE* f = std::fopen(p.str().c_str(), "wb");
        REQUIRE(f);
        std::fwrite(bytes.data(), 1, bytes.size(), f);
        std::fclose(f);
    };
    ByteLogReader r;
    write_file("NOTALOG.....");
    CHECK_FALSE(r.open(p.str()));
    CHECK(r.error().find("bad magic") != std::string::npos);
    CHECK(r.error().find(p.str()) != std::string::npos);
    write_file(std::string("R2DBYTES\x02\x00\x00\x00", 12));
    CHECK_FALSE(r.open(p.str()));
    CHECK(r.error().find("unsupported version 2") != std::string::npos);
    write_file("R2DB");
    CHECK_FALSE(r.open(p.str()));
    // A refused header leaves nothing to read, even when valid records follow it.
    {
        ByteLogRecord rec;
        write_file(std::string("R2DBYTES\x02\x00\x00\x00", 12) + std::string("\x01\0\0\0\0\0\0\0\x00\x02\x00\x00\x00QT", 15));
        CHECK_FALSE(r.open(p.str()));
        CHECK(r.next(rec) == ByteLogReader::Next::error);
        CHECK(rec.bytes.empty());
        write_file(std::string("R2DBYTES\x01\x00\x09\x00" "abc", 15));
        CHECK_FALSE(r.open(p.str()));
        CHECK(r.error().find("truncated header description") != std::string::npos);
        CHECK(r.description().empty());
        CHECK(r.next(rec) == ByteLogReader::Next::error);
    }
    CHECK_FALSE(r.open("/nonexistent/r2d.log"));
    CHECK(r.error().find("No such file") != std::string::npos);

    std::string good(std::string("R2DBYTES\x01\x00\x00\x00", 12));
    // kind 7 does not exist
    write_file(good + std::string("\x01\0\0\0\0\0\0\0\x07\x00\x00\x00\x00", 13));
    REQUIRE(r.open(p.str()));
    ByteLogRecord rec;
    CHECK(r.next(rec) == ByteLogReader::Next::error);
    CHECK(r.error().find("unknown record kind 7") != std::string::npos);
    // length beyond the limit
    write_file(good + std::string("\x01\0\0\0\0\0\0\0\x00\xff\xff\xff\x7f", 13));
    REQUIRE(r.open(p.str()));
    CHECK(r.next(rec) == ByteLogReader::Next::error);
    CHECK(r.error().find("exceeds the limit") != std::string::npos);
    // truncated payload
    write_file(good + std::string("\x01\0\0\0\0\0\0\0\x00\x05\x00\x00\x00QT", 15));
    REQUIRE(r.open(p.str()));
    CHECK(r.next(rec) == ByteLogReader::Next::error);
    CHECK(r.error().find("truncated record") != std::string::npos);
    // A record claiming the whole 16 MiB limit in a tiny file: memory follows the bytes present.
    write_file(good + std::string("\x01\0\0\0\0\0\0\0\x00\x00\x00\x00\x01QT", 15));
    REQUIRE(r.open(p.str()));
    ByteLogRecord big;
    CHECK(r.next(big) == ByteLogReader::Next::error);
    CHECK(r.error().find("truncated record") != std::string::npos);
    CHECK(big.bytes.capacity() < (std::size_t{1} << 20));
}

TEST_CASE("byte log header notes: written and read back in one place", "[transport][bytelog]") {
    const std::vector<ByteLogOption> driver{{"scan", "ME"}, {"cluster", "1"}, {"clock_period_ms", "60000"}};
    CHECK(format_byte_log_note("driver", driver) == "driver scan=ME cluster=1 clock_period_ms=60000");
    struct Case {
        std::string description;
        std::vector<ByteLogOption> options;
    };
    const Case cases[] = {
        {"r2d byte log; source tcp; clock CLOCK_MONOTONIC; driver scan=ME cluster=1 clock_period_ms=60000", driver},
        {"r2d byte log; driver scan=MD cluster=3; later note", {{"scan", "MD"}, {"cluster", "3"}}},
        {"r2d byte log; driver scan=MD  stray cluster=2", {{"scan", "MD"}, {"cluster", "2"}}},
        {"r2d byte log; source tcp", {}},
        {"", {}},
    };
    for (const Case& c : cases) {
        INFO(c.description);
        CHECK(parse_byte_log_note(c.description, "driver") == c.options);
    }
}

TEST_CASE("byte log magic is recognised from the file", "[transport][bytelog]") {
    const TempPath log("r2d-bytelog-magic");
    ByteLogWriter w;
    REQUIRE(w.open(log.str(), "note"));
    w.close();
    CHECK(starts_with_byte_log_magic(log.str()));
    const TempPath raw("r2d-raw-bytes");
    {
        std::FILE* f = std::fopen(raw.str().c_str(), "wb");
        REQUIRE(f != nullptr);
        std::fputs("QT\n", f);
        std::fclose(f);
    }
    CHECK_FALSE(starts_with_byte_log_magic(raw.str()));
    CHECK_FALSE(starts_with_byte_log_magic(raw.str() + ".missing"));
}

TEST_CASE("serial transport over a pty: raw bytes both ways, exclusive, unplug", "[transport][serial]") {
    Pty pty;
    asio::io_context io;
    SerialTransport t(io, pty.slave);
    CHECK(t.name() == "serial " + pty.slave);
    bool opened = false;
    TransportError open_err;
    t.async_open([&](const TransportError& e) { open_err = e; opened = true; });
    CHECK_FALSE(opened);  // never inline
    REQUIRE(run_until(io, opened));
    REQUIRE_FALSE(open_err);
    REQUIRE(t.is_open());

    // Raw mode: CR, NUL and bytes above 0x7f pass untouched in both directions.
    // The write's time is when it was handed to the tty, not when its completion ran after the
    // io thread's stall (the sleep).
    const std::string probe("QT\r\n\0\x7f\xfe\n", 9);
    bool wrote = false;
    std::int64_t write_ns = 0;
    t.async_write(probe, [&](const TransportError& e, std::size_t n, std::int64_t ns) {
        CHECK_FALSE(e);
        CHECK(n == probe.size());
        write_ns = ns;
        wrote = true;
    });
    const std::int64_t issued_ns = monotonic_now_ns();
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    REQUIRE(run_until(io, wrote));
    CHECK(write_ns > 0);
    CHECK(write_ns <= issued_ns);
    std::string at_master;
    for (int i = 0; i < 10 && at_master.size() < probe.size(); ++i) at_master += pty.read_some();
    CHECK(at_master == probe);

    pty.write_all(probe);
    std::string got;
    std::array<char, 64> buf{};
    while (got.size() < probe.size()) {
        bool done = false;
        t.async_read_some(buf, [&](const TransportError& e, std::size_t n, std::int64_t) {
            REQUIRE_FALSE(e);
            got.append(buf.data(), n);
            done = true;
        });
        REQUIRE(run_until(io, done));
    }
    CHECK(got == probe);

    // TIOCEXCL: a second open of the same port is refused, and the error names the path.
    // (CAP_SYS_ADMIN overrides TIOCEXCL, so as root the second open succeeds.)
    if (::geteuid() != 0) {
        SerialTransport second(io, pty.slave);
        bool second_done = false;
        TransportError second_err;
        second.async_open([&](const TransportError& e) { second_err = e; second_done = true; });
        REQUIRE(run_until(io, second_done));
        CHECK(second_err.code == std::errc::device_or_resource_busy);
        CHECK(second_err.message == "serial " + pty.slave + ": open: Device or resource busy");
    } else {
        WARN("running as root: TIOCEXCL exclusivity not observable");
    }

    // Unplug: the master closes; the pending read reports device loss.
    bool lost = false;
    TransportError lost_err;
    t.async_read_some(buf, [&](const TransportError& e, std::size_t, std::int64_t) { lost_err = e; lost = true; });
    pty.close_master();
    REQUIRE(run_until(io, lost));
    CHECK(lost_err);
    CHECK(is_device_loss(lost_err.code));
    CHECK(lost_err.message.find(pty.slave) != std::string::npos);
    t.close();
    CHECK_FALSE(t.is_open());
}

TEST_CASE("serial transport names the path in open errors", "[transport][serial]") {
    asio::io_context io;
    SerialTransport t(io, "/dev/nonexistent-r2d-tty");
    bool done = false;
    TransportError err;
    t.async_open([&](const TransportError& e) { err = e; done = true; });
    REQUIRE(run_until(io, done));
    CHECK(err.code == std::errc::no_such_file_or_directory);
    CHECK(err.message == "serial /dev/nonexistent-r2d-tty: open: No such file or directory");

    // A regular file is not a tty.
    TempPath p("r2d-not-a-tty");
    { std::FILE* f = std::fopen(p.str().c_str(), "w"); REQUIRE(f); std::fclose(f); }
    SerialTransport file(io, p.str());
    done = false;
    file.async_open([&](const TransportError& e) { err = e; done = true; });
    REQUIRE(run_until(io, done));
    CHECK(err);
    CHECK(err.message.find(p.str()) != std::string::npos);
    CHECK_FALSE(file.is_open());
}

TEST_CASE("serial transport opens at every rate a PTU-D48E host port may run at", "[transport][serial]") {
    // r2dlidard's [ptu] baud accepts these; a rate the transport refused would never open.
    const unsigned baud = GENERATE(600u, 1200u, 2400u, 4800u, 9600u, 19200u, 38400u, 57600u, 115200u);
    INFO(baud << " baud");
    Pty pty;
    asio::io_context io;
    SerialTransport t(io, pty.slave, SerialOptions{baud, true});
    bool opened = false;
    TransportError err;
    t.async_open([&](const TransportError& e) { err = e; opened = true; });
    REQUIRE(run_until(io, opened));
    CHECK_FALSE(err);
    CHECK(t.is_open());
    termios tio{};
    REQUIRE(::tcgetattr(pty.master, &tio) == 0);
    const std::pair<unsigned, speed_t> speeds[] = {{600, B600}, {1200, B1200}, {2400, B2400}, {4800, B4800}, {9600, B9600},
                                                   {19200, B19200}, {38400, B38400}, {57600, B57600}, {115200, B115200}};
    for (const auto& [rate, speed] : speeds)
        if (rate == baud) CHECK(::cfgetospeed(&tio) == speed);
}

TEST_CASE("serial transport aborts pending operations on close", "[transport][serial]") {
    Pty pty;
    asio::io_context io;
    SerialTransport t(io, pty.slave);
    bool opened = false;
    t.async_open([&](const TransportError&) { opened = true; });
    REQUIRE(run_until(io, opened));
    std::array<char, 16> buf{};
    bool done = false;
    TransportError err;
    t.async_read_some(buf, [&](const TransportError& e, std::size_t, std::int64_t) { err = e; done = true; });
    t.close();
    REQUIRE(run_until(io, done));
    CHECK(is_aborted(err.code));
}

TEST_CASE("tcp transport: connect, exchange, peer close, refused", "[transport][tcp]") {
    asio::io_context io;
    asio::ip::tcp::acceptor acceptor(io, {asio::ip::make_address("127.0.0.1"), 0});
    const auto port = std::to_string(acceptor.local_endpoint().port());
    asio::ip::tcp::socket peer(io);
    bool accepted = false;
    acceptor.async_accept(peer, [&](const boost::system::error_code& ec) { REQUIRE_FALSE(ec); accepted = true; });

    TcpTransport t(io, "127.0.0.1", port);
    CHECK(t.name() == "tcp 127.0.0.1:" + port);
    bool opened = false;
    TransportError err;
    t.async_open([&](const TransportError& e) { err = e; opened = true; });
    REQUIRE(run_until(io, opened));
    REQUIRE_FALSE(err);
    REQUIRE(run_until(io, accepted));
    CHECK(t.is_open());

    // Two queued writes arrive whole and in order. Each one's time is when it was handed to the
    // system, not when its completion ran: the first was, before the io thread stalled (the
    // sleep); the second waits for the first's completion and starts after the stall.
    int writes = 0;
    std::int64_t first_ns = 0, second_ns = 0;
    t.async_write("VV\n", [&](const TransportError& e, std::size_t, std::int64_t ns) {
        CHECK_FALSE(e);
        first_ns = ns;
        ++writes;
    });
    t.async_write("PP\n", [&](const TransportError& e, std::size_t, std::int64_t ns) {
        CHECK_FALSE(e);
        second_ns = ns;
        ++writes;
    });
    const std::int64_t issued_ns = monotonic_now_ns();
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    const std::int64_t stall_end_ns = monotonic_now_ns();
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    io.restart();
    while (writes < 2 && std::chrono::steady_clock::now() < until) io.run_for(std::chrono::milliseconds(5));
    REQUIRE(writes == 2);
    CHECK(first_ns > 0);
    CHECK(first_ns <= issued_ns);
    CHECK(second_ns >= stall_end_ns);
    std::string at_peer(6, '\0');
    asio::read(peer, asio::buffer(at_peer));
    CHECK(at_peer == "VV\nPP\n");

    asio::write(peer, asio::buffer(std::string("QT\n00P\n\n")));
    std::array<char, 64> buf{};
    std::string got;
    while (got.size() < 8) {
        bool done = false;
        t.async_read_some(buf, [&](const TransportError& e, std::size_t n, std::int64_t) {
            REQUIRE_FALSE(e);
            got.append(buf.data(), n);
            done = true;
        });
        REQUIRE(run_until(io, done));
    }
    CHECK(got == "QT\n00P\n\n");

    bool eof = false;
    t.async_read_some(buf, [&](const TransportError& e, std::size_t, std::int64_t) {
        CHECK(e.code == eof_error());
        CHECK(is_device_loss(e.code));
        CHECK(e.message.find("tcp 127.0.0.1:" + port) != std::string::npos);
        eof = true;
    });
    peer.close();
    REQUIRE(run_until(io, eof));
    t.close();

    // Nobody listens any more: refused, with the endpoint in the message.
    acceptor.close();
    TcpTransport refused(io, "127.0.0.1", port);
    bool done = false;
    refused.async_open([&](const TransportError& e) { err = e; done = true; });
    REQUIRE(run_until(io, done));
    CHECK(err);
    CHECK(err.message.find("tcp 127.0.0.1:" + port + ": connect") != std::string::npos);
    CHECK_FALSE(refused.is_open());
}

TEST_CASE("replay holds back replies until the request is written", "[transport][replay]") {
    TempPath p("r2d-replay-gate");
    {
        ByteLogWriter w;
        REQUIRE(w.open(p.str(), "t"));
        w.append(100, RecordKind::open, "x");
        w.append(200, RecordKind::rx, "early\n");
        w.append(300, RecordKind::tx, "QT\n");
        w.append(400, RecordKind::rx, "QT\n00P\n\n");
        w.append(500, RecordKind::close, "gone");
        w.append(600, RecordKind::open, "x");
        w.append(700, RecordKind::rx, "second");
    }
    asio::io_context io;
    ReplayTransport t(io, p.str());
    bool opened = false;
    t.async_open([&](const TransportError& e) { CHECK_FALSE(e); opened = true; });
    REQUIRE(run_until(io, opened));
    std::array<char, 4> small{};
    std::string got;
    std::int64_t last_ns = 0;
    auto read_once = [&](bool expect) {
        bool done = false;
        TransportError err;
        t.async_read_some(small, [&](const TransportError& e, std::size_t n, std::int64_t ns) {
            err = e;
            got.append(small.data(), n);
            last_ns = ns;
            done = true;
        });
        const bool ok = run_until(io, done, std::chrono::milliseconds(expect ? 5000 : 100));
        CHECK(ok == expect);
        return err;
    };
    // "early\n" spans two reads of a 4-byte buffer.
    CHECK_FALSE(read_once(true));
    CHECK_FALSE(read_once(true));
    CHECK(got == "early\n");
    CHECK(last_ns == 200);
    // Next comes a tx record: nothing until the host writes.
    got.clear();
    bool gated_done = false;
    t.async_read_some(small, [&](const TransportError& e, std::size_t n, std::int64_t) {
        CHECK_FALSE(e);
        got.append(small.data(), n);
        gated_done = true;
    });
    CHECK_FALSE(run_until(io, gated_done, std::chrono::milliseconds(100)));
    bool wrote = false;
    t.async_write("QX\n", [&](const TransportError& e, std::size_t n, std::int64_t ns) {
        CHECK_FALSE(e);
        CHECK(n == 3);
        CHECK(ns == 300);
        wrote = true;
    });
    REQUIRE(run_until(io, wrote));
    CHECK(t.stats().write_mismatches == 1);  // "QX" is not the recorded "QT"
    // The read that was waiting completes now.
    REQUIRE(run_until(io, gated_done));
    CHECK(got == "QT\n0");
    while (got.size() < 8) CHECK_FALSE(read_once(true));
    CHECK(got == "QT\n00P\n\n");
    CHECK(t.now_ns() == 400);
    // The close record is end of stream.
    const TransportError e = read_once(true);
    CHECK(e.code == eof_error());
    CHECK(t.reopenable());
    t.close();
    // Second segment.
    opened = false;
    t.async_open([&](const TransportError& e2) { CHECK_FALSE(e2); opened = true; });
    REQUIRE(run_until(io, opened));
    got.clear();
    while (got.size() < 6) CHECK_FALSE(read_once(true));
    CHECK(got == "second");
    CHECK(read_once(true).code == eof_error());
    CHECK(t.finished());
    CHECK_FALSE(t.reopenable());
    t.close();
    opened = false;
    TransportError last;
    t.async_open([&](const TransportError& e3) { last = e3; opened = true; });
    REQUIRE(run_until(io, opened));
    CHECK(last);
    CHECK(last.message.find("end of replay") != std::string::npos);
    CHECK(t.stats().segments_opened == 2);
}

TEST_CASE("paced replay keeps the recorded gaps", "[transport][replay]") {
    TempPath p("r2d-replay-pace");
    {
        ByteLogWriter w;
        REQUIRE(w.open(p.str(), "t"));
        w.append(1'000'000'000, RecordKind::rx, "a");
        w.append(1'400'000'000, RecordKind::rx, "b");  // 400 ms later
    }
    asio::io_context io;
    ReplayTransport t(io, p.str(), ReplayPacing::recorded);
    bool opened = false;
    t.async_open([&](const TransportError&) { opened = true; });
    REQUIRE(run_until(io, opened));
    std::array<char, 8> buf{};
    std::vector<std::int64_t> real;
    for (int i = 0; i < 2; ++i) {
        bool done = false;
        t.async_read_some(buf, [&](const TransportError& e, std::size_t, std::int64_t) {
            CHECK_FALSE(e);
            real.push_back(monotonic_now_ns());
            done = true;
        });
        REQUIRE(run_until(io, done));
    }
    // A lower bound only: a loaded machine may deliver later, never earlier.
    CHECK(real[1] - real[0] >= 380'000'000);
}

TEST_CASE("recorder logs opens, both directions and the end of stream", "[transport][recorder]") {
    TempPath src("r2d-rec-src");
    TempPath out("r2d-rec-out");
    {
        ByteLogWriter w;
        REQUIRE(w.open(src.str(), "t"));
        w.append(10, RecordKind::open, "x");
        w.append(20, RecordKind::tx, "VV\n");
        w.append(30, RecordKind::rx, "reply");
        w.append(40, RecordKind::close, "Input/output error");
    }
    asio::io_context io;
    {
        Recorder rec(std::make_unique<ReplayTransport>(io, src.str()), out.str());
        REQUIRE(rec.log_ok());
        bool step = false;
        rec.async_open([&](const TransportError&) { step = true; });
        REQUIRE(run_until(io, step));
        step = false;
        rec.async_write("VV\n", [&](const TransportError&, std::size_t, std::int64_t) { step = true; });
        REQUIRE(run_until(io, step));
        std::array<char, 64> buf{};
        for (int i = 0; i < 2; ++i) {
            step = false;
            rec.async_read_some(buf, [&](const TransportError&, std::size_t, std::int64_t) { step = true; });
            REQUIRE(run_until(io, step));
        }
        rec.close();
    }
    ByteLogReader r;
    REQUIRE(r.open(out.str()));
    CHECK(r.description().find("replay " + src.str()) != std::string::npos);
    ByteLogRecord x;
    std::vector<std::pair<RecordKind, std::string>> seen;
    std::vector<std::int64_t> times;
    while (r.next(x) == ByteLogReader::Next::record) {
        seen.emplace_back(x.kind, x.bytes);
        times.push_back(x.host_ns);
    }
    REQUIRE(seen.size() == 4);
    CHECK(seen[0].first == RecordKind::open);
    CHECK(seen[1] == std::make_pair(RecordKind::tx, std::string("VV\n")));
    CHECK(seen[2] == std::make_pair(RecordKind::rx, std::string("reply")));
    CHECK(seen[3].first == RecordKind::close);
    CHECK(times[1] == 20);  // the stamps the transport gave, not the recorder's own clock
    CHECK(times[2] == 30);

    // An unwritable log does not stop the transport.
    Recorder bad(std::make_unique<ReplayTransport>(io, src.str()), "/nonexistent/dir/out.r2dlog");
    CHECK_FALSE(bad.log_ok());
    CHECK(bad.log_error().find("/nonexistent/dir/out.r2dlog") != std::string::npos);
    bool opened = false;
    TransportError e;
    bad.async_open([&](const TransportError& err) { e = err; opened = true; });
    REQUIRE(run_until(io, opened));
    CHECK_FALSE(e);
}

