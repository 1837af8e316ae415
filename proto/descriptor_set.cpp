#include "descriptor_set.hpp"

#include <set>
#include <stdexcept>

#include <google/protobuf/descriptor.h>
#include <google/protobuf/descriptor.pb.h>

namespace stereoflow {
namespace {

void add_file(const google::protobuf::FileDescriptor* f, std::set<std::string>& seen,
              google::protobuf::FileDescriptorSet& set) {
  if (!seen.insert(f->name()).second) return;
  for (int i = 0; i < f->dependency_count(); ++i) add_file(f->dependency(i), seen, set);
  f->CopyTo(set.add_file());
}

}  // namespace

std::string file_descriptor_set(const std::string& full_message_name) {
  const auto* d =
      google::protobuf::DescriptorPool::generated_pool()->FindMessageTypeByName(full_message_name);
  if (!d) throw std::runtime_error("no protobuf message " + full_message_name + " in this build");
  google::protobuf::FileDescriptorSet set;
  std::set<std::string> seen;
  add_file(d->file(), seen, set);
  return set.SerializeAsString();
}

}  // namespace stereoflow
