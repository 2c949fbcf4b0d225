<!-- caustic-glass: a rough-glass blob (GGX, alpha 0.05; a coarse mesh with smooth vertex
     normals) on a diffuse floor before two walls, lit by a small, very bright area light (a sun)
     and a dim constant sky. The camera sees the caustic on the floor directly and through the
     glass. Ours, CC0 (see SOURCE.md). -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="resx" value="320"/>
    <default name="resy" value="180"/>

    <integrator type="path">
        <integer name="max_depth" value="12"/>
        <integer name="rr_depth" value="5"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="42"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="-2.5, 4.2, 7.0" target="-0.6, 0.4, -0.6" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$resx"/>
            <integer name="height" value="$resy"/>
            <rfilter type="box"/>
            <string name="pixel_format" value="rgb"/>
        </film>
    </sensor>

    <bsdf type="diffuse" id="floor">
        <rgb name="reflectance" value="0.6, 0.6, 0.58"/>
    </bsdf>
    <bsdf type="diffuse" id="wall">
        <rgb name="reflectance" value="0.55, 0.45, 0.35"/>
    </bsdf>
    <bsdf type="roughdielectric" id="glass">
        <string name="distribution" value="ggx"/>
        <float name="alpha" value="0.05"/>
        <float name="int_ior" value="1.5"/>
        <float name="ext_ior" value="1.0"/>
    </bsdf>

    <!-- floor (y = 0), back wall (z = -4), left wall (x = -5) -->
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="-90"/><scale x="6" z="6"/></transform>
        <ref id="floor"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale x="6" y="3"/><translate y="3" z="-4"/></transform>
        <ref id="wall"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate y="1" angle="90"/><scale y="3" z="6"/><translate x="-5" y="3"/></transform>
        <ref id="wall"/>
    </shape>

    <!-- the glass blob, resting just above the floor -->
    <shape type="obj">
        <string name="filename" value="meshes/blob.obj"/>
        <transform name="to_world"><translate y="1.0"/></transform>
        <ref id="glass"/>
    </shape>

    <!-- the sun: a small rectangle far away, facing the blob -->
    <shape type="rectangle">
        <transform name="to_world">
            <scale x="0.5" y="0.5"/>
            <lookat origin="7.5, 11.5, 6" target="0, 1, 0" up="0, 1, 0"/>
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="1080, 1010, 900"/>
        </emitter>
    </shape>

    <!-- dim sky -->
    <emitter type="constant">
        <rgb name="radiance" value="0.04, 0.05, 0.07"/>
    </emitter>
</scene>
