<?xml version="1.0" encoding="utf-8"?>
<!--
  A true hyperboloid of one sheet, x^2 + z^2 - y^2 = 100^2 for |y| <= 250 (the fourth geometry;
  the reference's "hyperboloid1" is a saddle, see saddle.xml): u = atan2(x, z) 320/pi,
  v = (y/100) 320/pi (the sphere's 320/pi per radian at the waist), light normalize(0.3, 0.5, 1).
  An ordinary right-handed camera at (0, 80, 560) looking at the waist; the u seam is at the back.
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
            <lookat origin="0, 80, 560" target="0, 0, 0" up="0, 1, 0"/>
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
        <string name="filename" value="meshes/hyperboloid.ply"/>
        <bsdf type="diffuse">
            <texture type="bandlimited" name="reflectance">
                <string name="shader" value="$shader"/>
                <string name="rule" value="$rule"/>
                <string name="rho" value="$rho"/>
                <integer name="samples" value="$samples"/>
                <string name="parallax" value="$parallax"/>
                <float name="time" value="$time"/>
                <float name="sigma_pixel" value="$sigma"/>
                <vector name="light" x="0.3" y="0.5" z="1"/>
            </texture>
        </bsdf>
    </shape>
</scene>
