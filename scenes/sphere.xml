<?xml version="1.0" encoding="utf-8"?>
<!--
  The paper's sphere (PAPER.md "Geometries"): radius 175 at the origin, u = atan2(Nx, Nz) 320/pi,
  v = acos(Ny) 320/pi, light normalize(-0.3, -0.5, 1). The camera is the reference's, ray for
  pixel (x, y): (x - W/2) R + (y - H/2) D - (W/2) B with R = (1, 0, 0), D = (0, cos a, sin a),
  B = (0, -sin a, cos a), a = 30 degrees, from (0, -300 tan a, 300): horizontal distance 300,
  30 degrees off the equator. In the reference's world (row y grows along +D) that camera is a
  mirror image of a right-handed one; to_world below (columns -R, -D, forward, origin; det -1)
  reproduces it exactly, so images match the reference pixel for pixel.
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
        <float name="near_clip" value="0.1"/>
        <float name="far_clip" value="1e6"/>
        <transform name="to_world">
            <!-- columns: camera x = -R, camera y = -D, camera z = forward, origin -->
            <matrix value="-1  0           0           0
                            0 -0.8660254   0.5        -173.20508076
                            0 -0.5        -0.8660254   300
                            0  0           0           1"/>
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
        <string name="filename" value="meshes/sphere.ply"/>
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
