// The project's one error type for fallible operations: a call that can fail returns
// `Result<T>` (tl::expected, the shape of C++23's std::expected) holding either its value or an
// `Error` that says, in words a user can act on, what failed. Codecs keep returning their own
// decode values (frame / error / need-more) and never log; this type is for operations.
#pragma once

#include <tl/expected.hpp>

#include <string>
#include <utility>

namespace r2d {

/// What went wrong, as one message for a person (a log line, an ERROR reply, a tool's stderr).
struct Error {
    std::string message;

    /// The same error with `context` in front ("state file: " + message).
    [[nodiscard]] Error with_context(std::string_view context) const {
        return Error{std::string(context) + message};
    }
    friend bool operator==(const Error&, const Error&) = default;
};

/// A value or the Error that prevented it; `Result<>` is success or an Error.
template <class T = void>
using Result = tl::expected<T, Error>;

/// A value or an error of a layer's own type, for callers that branch on what failed (a JSON
/// refusal's kind, a configuration error's file:line:column): the same shape as Result.
template <class T, class E>
using Expected = tl::expected<T, E>;

/// `return r2d::fail("cannot open " + path);` in a function returning any Result<T>.
[[nodiscard]] inline tl::unexpected<Error> fail(std::string message) {
    return tl::unexpected<Error>(Error{std::move(message)});
}

}  // namespace r2d
