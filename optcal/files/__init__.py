"""The files: robot, plate and measurement files, tables, sockets, URDF, atomic writes."""
