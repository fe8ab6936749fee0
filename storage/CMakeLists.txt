# storage/: codecs and stores. Targets:
#   hdmap_codec   (storage/codec)  tile <-> bytes; linked by the client, so no SQLite here.
#   hdmap_storage (storage/)       SQLite/file stores (the server issue).
# Later issues add the targets; gRPC and PCL are never linked here (docs/architecture.md).
