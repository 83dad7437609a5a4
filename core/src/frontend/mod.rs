//! Front end: everything between the raw sensor data and the CNN (paper sections 3.1 and 3.2).
