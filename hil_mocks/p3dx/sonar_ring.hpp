#pragma once
// The P3DX's sonar ring: each transducer's position (mm) and heading (deg) in the robot frame,
// front array then rear (numbers 0..15 as the SIP reports them). The emulated P3DX and the
// exploration harness cast the same ring.
namespace splam::hil {

struct SonarMount {
  double x_mm, y_mm, th_deg;
};
inline constexpr int kSonarCount = 16;
inline constexpr SonarMount kSonars[kSonarCount] = {
    {69, 136, 90},     {114, 119, 50},     {148, 78, 30},      {166, 27, 10},
    {166, -27, -10},   {148, -78, -30},    {114, -119, -50},   {69, -136, -90},
    {-157, -136, -90}, {-203, -119, -130}, {-237, -78, -150},  {-255, -27, -170},
    {-255, 27, 170},   {-237, 78, 150},    {-203, 119, 130},   {-157, 136, 90}};

}  // namespace splam::hil
