<?xml version="1.0" encoding="utf-8"?>
<!--
  The reference's "hyperboloid1", in fact the saddle y = (z^2 - x^2)/900 (PAPER.md "Geometries"),
  u = x/10, v = z/10, light normalize(-0.3, -0.5, 1). The reference's camera: theta = 45 degrees
  around y, alpha = 60 degrees, origin (600 sin theta, -600 tan alpha, 600 cos theta) (horizontal
  distance 600), ray for pixel (x, y): (x - W/2) R + (y - H/3) D + (W/2) F with
  R = (cos theta, 0, -sin theta), D = (sin alpha sin theta, cos alpha, sin alpha cos theta),
  F = (-cos alpha sin theta, sin alpha, -cos alpha cos theta): the optical axis (towards the
  origin) meets row H/3 (principal_point_offset_y = 1/2 - 1/3). Mirror camera as on the sphere
  (to_world columns -R, -D, F, origin; det -1), so images match the reference.
  The mesh is a graded grid out to |x|, |z| = 30000, reaching to the horizon.
  Defaults render a smoothed image the way it must be rendered: 1 spp at the pixel centre
  (stratified, no jitter) with a box film filter. Ground truth / supersampling:
      -D rule=none -D rfilter=gaussian -D jitter=true -D spp=1024
  Parameters: shader, rule (none|dorn|gaussian|box|tent|mc|footprint_exact|choices.json), rho, samples,
  parallax (none|ripples|spheres), time, sigma, width, height, spp, rfilter, jitter, integrator.
-->
<scene version="3.0.0">
    <default name="shader" value="checkerboard"/>
    <default name="rule" value="gaussian"/>
    <default name="rho" value="zero"/>
    <default name="samples" value="8"/>
    <default name="parallax" value="none"/>
    <default name="time" value="0"/>
    <default name="sigma" value="0.5"/>
    <default name="width" value="480"/>
    <default name="height" value="320"/>
    <default name="spp" value="1"/>
    <default name="rfilter" value="box"/>
    <default name="jitter" value="false"/>
    <default name="integrator" value="footprint"/>

    <integrator type="$integrator"/>

    <sensor type="perspective">
        <float name="fov" value="90"/>
        <string name="fov_axis" value="x"/>
        <float name="principal_point_offset_y" value="0.16666667"/>
        <float name="near_clip" value="0.1"/>
        <float name="far_clip" value="1e6"/>
        <transform name="to_world">
            <!-- columns: camera x = -R, camera y = -D, camera z = forward F, origin -->
            <matrix value="-0.70710678 -0.61237244 -0.35355339   424.26406872
                            0          -0.5         0.8660254  -1039.23048454
                            0.70710678 -0.61237244 -0.35355339   424.26406872
                            0           0           0              1"/>
        </transform>
        <sampler type="stratified">
            <integer name="sample_count" value="$spp"/>
            <boolean name="jitter" value="$jitter"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$width"/>
            <integer name="height" value="$height"/>
            <string name="pixel_format" value="rgb"/>
            <rfilter type="$rfilter"/>
        </film>
    </sensor>

    <shape type="ply" id="surface">
        <string name="filename" value="meshes/saddle.ply"/>
        <bsdf type="diffuse">
            <texture type="bandlimited" name="reflectance">
                <string name="shader" value="$shader"/>
                <string name="rule" value="$rule"/>
                <string name="rho" value="$rho"/>
                <integer name="samples" value="$samples"/>
                <string name="parallax" value="$parallax"/>
                <float name="time" value="$time"/>
                <float name="sigma_pixel" value="$sigma"/>
                <vector name="light" x="-0.3" y="-0.5" z="1"/>
            </texture>
        </bsdf>
    </shape>
</scene>
