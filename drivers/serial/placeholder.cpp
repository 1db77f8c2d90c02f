// Keeps splam_drivers non-empty until the serial port lands.
namespace splam::drivers { int splam_drivers_anchor = 0; }
