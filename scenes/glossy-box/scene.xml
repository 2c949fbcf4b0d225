<!-- pathguide's default scene: a small glossy Cornell box built only from analytic shapes, so it
     needs no mesh files. A gold GGX sphere, a rough-plastic block and glossy side walls under a
     small ceiling light: glossy interreflection where guiding helps, rendering in seconds. -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="256"/>

    <integrator type="path">
        <integer name="max_depth" value="8"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="38"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="0, 1, 3.9" target="0, 1, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <bsdf type="diffuse" id="white">
        <rgb name="reflectance" value="0.73, 0.71, 0.68"/>
    </bsdf>
    <bsdf type="roughplastic" id="red">
        <string name="distribution" value="ggx"/>
        <float name="alpha" value="0.2"/>
        <rgb name="diffuse_reflectance" value="0.63, 0.065, 0.05"/>
    </bsdf>
    <bsdf type="roughplastic" id="green">
        <string name="distribution" value="ggx"/>
        <float name="alpha" value="0.2"/>
        <rgb name="diffuse_reflectance" value="0.14, 0.45, 0.091"/>
    </bsdf>
    <bsdf type="roughconductor" id="gold">
        <string name="distribution" value="ggx"/>
        <float name="alpha" value="0.08"/>
        <rgb name="eta" value="0.143036, 0.375307, 1.44205"/>
        <rgb name="k" value="3.983, 2.38556, 1.60336"/>
    </bsdf>
    <bsdf type="roughplastic" id="block">
        <string name="distribution" value="ggx"/>
        <float name="alpha" value="0.1"/>
        <rgb name="diffuse_reflectance" value="0.2, 0.25, 0.6"/>
    </bsdf>

    <!-- floor, ceiling, back wall -->
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="-90"/></transform>
        <ref id="white"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><translate y="2"/></transform>
        <ref id="white"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><translate y="1" z="-1"/></transform>
        <ref id="white"/>
    </shape>
    <!-- left (red) and right (green) walls -->
    <shape type="rectangle">
        <transform name="to_world"><rotate y="1" angle="90"/><translate x="-1" y="1"/></transform>
        <ref id="red"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate y="1" angle="-90"/><translate x="1" y="1"/></transform>
        <ref id="green"/>
    </shape>

    <!-- the light: a small rectangle just below the ceiling, facing down -->
    <shape type="rectangle">
        <transform name="to_world">
            <scale value="0.22"/><rotate x="1" angle="90"/><translate y="1.99"/>
        </transform>
        <ref id="white"/>
        <emitter type="area">
            <rgb name="radiance" value="24, 20, 14"/>
        </emitter>
    </shape>

    <shape type="sphere">
        <point name="center" x="-0.42" y="0.4" z="-0.25"/>
        <float name="radius" value="0.4"/>
        <ref id="gold"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="0.28" y="0.45" z="0.28"/><rotate y="1" angle="25"/><translate x="0.45" y="0.45" z="0.25"/>
        </transform>
        <ref id="block"/>
    </shape>
</scene>
