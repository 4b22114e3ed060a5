<?xml version="1.0" encoding="utf-8"?>
<!--
  The paper's plane (PAPER.md "Geometries"): the plane z = 0, u = world x, v = world y,
  seen from height 50 looking horizontally along -y, the horizon just above the top row
  (the reference's camera: ray (W/2 - x, -W/2, -(y + 1)) for pixel (x, y), 90 degree
  horizontal field of view; principal_point_offset_y = 1/2 + 1/320 puts the optical axis
  one 480x320-pixel above the top edge). Grazing angles, and aliasing, grow towards the top.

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
        <float name="principal_point_offset_y" value="0.503125"/>
        <float name="near_clip" value="0.1"/>
        <float name="far_clip" value="1e6"/>
        <transform name="to_world">
            <lookat origin="0, 0, 50" target="0, -1, 50" up="0, 0, 1"/>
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
        <string name="filename" value="meshes/plane.ply"/>
        <bsdf type="diffuse">
            <texture type="bandlimited" name="reflectance">
                <string name="shader" value="$shader"/>
                <string name="rule" value="$rule"/>
                <string name="rho" value="$rho"/>
                <integer name="samples" value="$samples"/>
                <string name="parallax" value="$parallax"/>
                <float name="time" value="$time"/>
                <float name="sigma_pixel" value="$sigma"/>
                <vector name="light" x="0.3" y="0.8" z="1"/>
            </texture>
        </bsdf>
    </shape>
</scene>
