// Symbol visibility of the client library: it is built with hidden visibility so that its
// private dependencies (protobuf-generated code, ZeroMQ wrappers) do not leak into a planner.
#pragma once

#if defined(__GNUC__) || defined(__clang__)
#define STEREOFLOW_CLIENT_API __attribute__((visibility("default")))
#else
#define STEREOFLOW_CLIENT_API
#endif
