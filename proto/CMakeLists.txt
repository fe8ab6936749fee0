# Generated code for proto/hdmap/v1/*.proto, built without -Werror:
#   hdmap_proto      messages only (protobuf): storage may use these as on-disk formats;
#   hdmap_proto_grpc the service stubs (gRPC): only server/ and client/ link it.
# Consumers include "hdmap/v1/<name>.pb.h" / "hdmap/v1/<name>.grpc.pb.h".
set(HDMAP_PROTOS
  hdmap/v1/common.proto
  hdmap/v1/drive_log.proto
  hdmap/v1/geometry.proto
  hdmap/v1/maps.proto
  hdmap/v1/uploads.proto
  hdmap/v1/jobs.proto
  hdmap/v1/tiles.proto
  hdmap/v1/changes.proto
  hdmap/v1/map_service.proto
  grpc/health/v1/health.proto
  google/rpc/status.proto
  google/rpc/error_details.proto)
set(HDMAP_GRPC_PROTOS hdmap/v1/map_service.proto grpc/health/v1/health.proto)

set(gen ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${gen})
set(srcs)
set(grpc_srcs)
foreach(p ${HDMAP_PROTOS})
  string(REGEX REPLACE "\\.proto$" "" base ${p})
  set(outs ${gen}/${base}.pb.cc ${gen}/${base}.pb.h)
  set(grpc_args)
  if(p IN_LIST HDMAP_GRPC_PROTOS)
    list(APPEND outs ${gen}/${base}.grpc.pb.cc ${gen}/${base}.grpc.pb.h)
    set(grpc_args --grpc_out=${gen} --plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>)
  endif()
  add_custom_command(
    OUTPUT ${outs}
    COMMAND protobuf::protoc
    ARGS --proto_path=${CMAKE_CURRENT_SOURCE_DIR} --cpp_out=${gen} ${grpc_args}
         ${CMAKE_CURRENT_SOURCE_DIR}/${p}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${p} protobuf::protoc gRPC::grpc_cpp_plugin
    COMMENT "protoc ${p}")
  list(APPEND srcs ${gen}/${base}.pb.cc)
  if(p IN_LIST HDMAP_GRPC_PROTOS)
    list(APPEND grpc_srcs ${gen}/${base}.grpc.pb.cc)
  endif()
endforeach()

add_library(hdmap_proto STATIC ${srcs})
target_include_directories(hdmap_proto SYSTEM PUBLIC ${gen})
target_link_libraries(hdmap_proto PUBLIC protobuf::libprotobuf)
add_library(hdmap::proto ALIAS hdmap_proto)

add_library(hdmap_proto_grpc STATIC ${grpc_srcs})
target_link_libraries(hdmap_proto_grpc PUBLIC hdmap_proto gRPC::grpc++)
add_library(hdmap::proto_grpc ALIAS hdmap_proto_grpc)
