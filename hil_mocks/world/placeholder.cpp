// Keeps splam_hil non-empty until the world model lands.
namespace splam::hil { int splam_hil_anchor = 0; }
