//! Object shapes: parry shapes, mass properties and triangle-mesh export.
