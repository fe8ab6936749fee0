# workers/: the processing pipeline (register -> dynamic removal -> change mask -> tile update).
# Target hdmap_workers arrives with the workers issue; it may link storage, codec and core only.
