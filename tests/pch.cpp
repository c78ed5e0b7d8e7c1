// The donor of the tests' precompiled header (pch.hpp).
